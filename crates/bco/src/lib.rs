//! Learners from demonstrations: the networks (policy and inverse dynamics model), BC, BCO,
//! BCO*, and their evaluation in normalized reward.

pub mod nn;
