//! Behaviours of the second paper: controllers, fusion (eq. 16), torque resolver (Fig. 4), output conditioning.
