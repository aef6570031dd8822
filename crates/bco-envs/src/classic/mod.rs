//! Gymnasium 1.4's classic-control environments, exact to the bit.
//!
//! From the same state and the same actions each env gives the float32 observations, float64
//! rewards and flags that Gymnasium gives (the fixture tests replay recorded Gymnasium episodes).
//! Internal state is float64 as in Gymnasium, and every operation rounds in the dtype NumPy uses
//! for it; the private `numpy` module holds the NumPy/CPython semantics this needs.
//!
//! Where Gymnasium ends up in the C math library (`math.cos`, `np.cos`/`np.sin` of a float64,
//! `x ** 2` on a NumPy scalar, which is libm's `pow` and not always `x * x`), so do these envs,
//! through Rust's `f64::cos`/`sin`/`powf`: the results are the platform libm's on both sides.
//! The fixtures were recorded on x86-64 Linux with glibc 2.36.
//!
//! Reset draws come from each env's own [`crate::EnvRng`], from the same distributions as
//! Gymnasium's (the generator, and so the exact draws, differ from NumPy's PCG64).
//!
//! [`Env::set_state`](crate::Env::set_state) is `env.unwrapped.state = np.array(state,
//! dtype=np.float64)`: the next step computes from a float64 state. This matters for two envs,
//! whose Gymnasium state is float32 at times: Acrobot right after reset (its observation there
//! uses NumPy's float32 `cos`/`sin`), and MountainCarContinuous after every step (its next step
//! computes in float32).

mod acrobot;
mod cartpole;
mod mountain_car;
mod mountain_car_continuous;
mod numpy;
mod pendulum;

pub use acrobot::Acrobot;
pub use cartpole::CartPole;
pub use mountain_car::MountainCar;
pub use mountain_car_continuous::MountainCarContinuous;
pub use pendulum::Pendulum;

use crate::{Action, EnvError, Space};

/// The integer of a discrete action, after `space.check_action`.
pub(crate) fn discrete_action(
    space: &Space,
    env: &str,
    action: &Action,
) -> Result<usize, EnvError> {
    space.check_action(env, action)?;
    match action {
        Action::Discrete(a) => Ok(*a),
        Action::Continuous(_) => Err(EnvError::WrongActionKind {
            env: env.to_string(),
            expected: "discrete",
            got: "continuous",
        }),
    }
}

/// The values of a continuous action, after `space.check_action` (so of the right length).
pub(crate) fn continuous_action<'a>(
    space: &Space,
    env: &str,
    action: &'a Action,
) -> Result<&'a [f32], EnvError> {
    space.check_action(env, action)?;
    match action {
        Action::Continuous(v) => Ok(v),
        Action::Discrete(_) => Err(EnvError::WrongActionKind {
            env: env.to_string(),
            expected: "continuous",
            got: "discrete",
        }),
    }
}

/// The error for `step` before any `reset` or `set_state`.
pub(crate) fn reset_needed(env: &str) -> EnvError {
    EnvError::ResetNeeded {
        env: env.to_string(),
    }
}
