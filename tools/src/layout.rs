//! Deterministic skin cell layouts: hexagonal cells on cylinders fitted to the links.
