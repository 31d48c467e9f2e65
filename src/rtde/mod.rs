//! RTDE: codec, async client, the robot program.
