//! skin-protocol: the skin interface-box wire format (SPEC.md).
#![cfg_attr(not(feature = "std"), no_std)]
