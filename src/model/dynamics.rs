//! Rigid-body dynamics: G(q), C(q, qd) qd, M(q), inverse and forward dynamics.
