//! The PNG canvas lives in the skind crate (`skind::sim::plot`), shared with `skind demo`.

pub use skind::sim::plot::*;
