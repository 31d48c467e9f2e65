//! Robot models: parameters, forward kinematics, Jacobians, dynamics.

pub mod dynamics;
pub mod jacobian;
pub mod kinematics;
pub mod robot;

pub use kinematics::{Frames, forward_kinematics};
pub use robot::{DOF, DhJoint, JointLimits, LinkInertial, RobotModel, SPEEDJ_MAX_ACCELERATION};
