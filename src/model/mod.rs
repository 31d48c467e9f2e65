//! Robot models: parameters, forward kinematics, dynamics.

pub mod kinematics;
pub mod robot;

pub use kinematics::{Frames, forward_kinematics};
pub use robot::{DOF, DhJoint, JointLimits, LinkInertial, RobotModel};
