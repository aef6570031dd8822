//! MountainCarContinuous-v0 (`gymnasium.envs.classic_control.continuous_mountain_car`).
//!
//! The subtle env for bit-exactness. Gymnasium stores the state as a float32 array after every
//! step (but float64 after reset), and the force is either the float32 action or, when it was
//! clipped, the Python float ±1.0. Under NumPy 2's promotion rules (NEP 50) that decides, term by
//! term, whether the update rounds in float32 or float64, and whether the bound comparisons are
//! made against `0.07` or `np.float32(0.07)`. The step below is a line-by-line transcription on
//! [`Num`], which carries each value's dtype.
//!
//! Goal position 0.45, power 0.0015; reward `100` on reaching the goal minus
//! `0.1 * action[0]**2` on the *unclipped* action.

use super::numpy::{Num, libm_pow, py_max, py_min, uniform};
use super::{continuous_action, reset_needed};
use crate::env::classic_state;
use crate::{Action, Env, EnvError, EnvRng, PhysicalState, Space, Step, seeded_rng};

const ID: &str = "MountainCarContinuous-v0";
const LAYOUT: &str = "[position, velocity]";

const MIN_ACTION: f64 = -1.0;
const MAX_ACTION: f64 = 1.0;
const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.45;
const GOAL_VELOCITY: f64 = 0.0;
const POWER: f64 = 0.0015;

/// MountainCarContinuous-v0: the mountain car with a force in [-1, 1].
pub struct MountainCarContinuous {
    /// `[position, velocity]` with their NumPy dtype: float64 after reset/`set_state`, float32
    /// after a step.
    state: Option<[Num; 2]>,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl MountainCarContinuous {
    pub fn new() -> Self {
        Self {
            state: None,
            rng: seeded_rng(0),
            observation_space: Space::boxed(
                vec![MIN_POSITION as f32, -MAX_SPEED as f32],
                vec![MAX_POSITION as f32, MAX_SPEED as f32],
            ),
            action_space: Space::uniform_box(MIN_ACTION as f32, MAX_ACTION as f32, 1),
        }
    }

    fn obs(state: [Num; 2]) -> Vec<f32> {
        state.iter().map(|x| x.to_f32()).collect()
    }
}

impl Default for MountainCarContinuous {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for MountainCarContinuous {
    fn id(&self) -> &str {
        ID
    }

    fn observation_space(&self) -> &Space {
        &self.observation_space
    }

    fn action_space(&self) -> &Space {
        &self.action_space
    }

    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        if let Some(seed) = seed {
            self.rng = seeded_rng(seed);
        }
        // `np.array([uniform(-0.6, -0.4), 0])`: a float64 array.
        let state = [Num::F64(uniform(&mut self.rng, -0.6, -0.4)), Num::F64(0.0)];
        self.state = Some(state);
        Ok(Self::obs(state))
    }

    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let a = continuous_action(&self.action_space, ID, action)?[0];
        let [mut position, mut velocity] = self.state.ok_or_else(|| reset_needed(ID))?;
        use Num::Py;

        // `min(max(action[0], min_action), max_action)`: the float32 action, or the Python float
        // bound that replaced it.
        let force = py_min(py_max(Num::F32(a), Py(MIN_ACTION)), Py(MAX_ACTION));
        // `math.cos(3 * position)`: `3 * position` keeps the state's dtype, `math.cos` widens.
        let cos = Py((Py(3.0) * position).to_f64().cos());
        velocity = velocity + (force * Py(POWER) - Py(0.0025) * cos);
        if velocity > Py(MAX_SPEED) {
            velocity = Py(MAX_SPEED);
        }
        if velocity < Py(-MAX_SPEED) {
            velocity = Py(-MAX_SPEED);
        }
        position = position + velocity;
        if position > Py(MAX_POSITION) {
            position = Py(MAX_POSITION);
        }
        if position < Py(MIN_POSITION) {
            position = Py(MIN_POSITION);
        }
        if position == Py(MIN_POSITION) && velocity < Py(0.0) {
            velocity = Py(0.0);
        }
        let terminated = position >= Py(GOAL_POSITION) && velocity >= Py(GOAL_VELOCITY);

        // `reward = 0; if terminated: reward = 100.0; reward -= math.pow(action[0], 2) * 0.1`
        let base = if terminated { 100.0 } else { 0.0 };
        let reward = base - libm_pow(f64::from(a), 2.0) * 0.1;

        // `self.state = np.array([position, velocity], dtype=np.float32)`
        let state = [Num::F32(position.to_f32()), Num::F32(velocity.to_f32())];
        self.state = Some(state);
        Ok(Step {
            obs: Self::obs(state),
            reward,
            terminated,
            truncated: false,
        })
    }

    /// `[position, velocity]` (float32 values after a step, widened exactly); empty before the
    /// first reset.
    fn state(&self) -> Result<PhysicalState, EnvError> {
        Ok(PhysicalState::Classic {
            state: self
                .state
                .map(|s| s.iter().map(|x| x.to_f64()).collect())
                .unwrap_or_default(),
        })
    }

    /// Installs a float64 state, as `env.unwrapped.state = np.array(state)`.
    fn set_state(&mut self, state: &PhysicalState) -> Result<Vec<f32>, EnvError> {
        let [p, v] = classic_state::<2>(ID, state, LAYOUT)?;
        let state = [Num::F64(p), Num::F64(v)];
        self.state = Some(state);
        Ok(Self::obs(state))
    }
}
