//! The generator of each stage of a run, derived from the run's seed alone, so that a resumed
//! run draws what an uninterrupted one would.

use bco_envs::{EnvRng, seeded_rng};
use rand::SeedableRng;

/// The generator of one purpose (policy fit, inverse fit, rollouts) at one iteration.
pub fn stage_rng(seed: u64, purpose: Stage, iteration: usize) -> EnvRng {
    let mut root = seeded_rng(seed ^ (purpose as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    root.set_stream(iteration as u64);
    EnvRng::from_rng(&mut root)
}

/// What a stage generator is for.
#[derive(Clone, Copy, Debug)]
#[repr(u64)]
pub enum Stage {
    PolicyFit = 1,
    InverseFit = 2,
    Rollouts = 3,
    RandomInteraction = 4,
    /// The bootstrap members of BCO*'s inverse dynamics ensemble (`bco::semi_supervised`).
    InverseEnsemble = 5,
    /// The unlabeled draws of BCO*'s consistency training (`bco::semi_supervised`).
    Consistency = 6,
}
