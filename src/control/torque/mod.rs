//! The skin torque core (first paper): cell-wise (Alg. 2) and component-wise (eq. 11-20) torque, data-mode (Alg. 3-4) and event-mode (Alg. 5-6) controllers.
