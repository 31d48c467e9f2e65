//! Skin cells: raw samples, normalisation with per-cell baseline and scale, Alg. 1 force fusion.
