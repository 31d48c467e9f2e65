//! Geometric Jacobians of points on the arm (first paper, eq. 3-4).
