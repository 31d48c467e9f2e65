//! Controllers: the skin torque core of the first paper (`torque`) and the behaviours of the
//! second paper (`behaviour`: gravity, damping, sliding-mode and spline joint control, fusion,
//! torque resolver, output conditioning).

pub mod behaviour;
pub mod torque;
