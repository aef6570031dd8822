//! Pendulum-v1 (`gymnasium.envs.classic_control.pendulum.PendulumEnv`).
//!
//! State `[th, thdot]` (float64), observation `[cos th, sin th, thdot]`. The torque `u` is
//! `np.clip(action, -2, 2)[0]`, an `np.float32`, so under NEP 50 the terms `0.001 * u**2` and
//! `3.0 * u` are computed in float32 (`u**2` by the C library's `powf`) before they join the
//! float64 sums. `th**2` and `thdot**2` call libm's `pow`, not `x * x`. Never terminates.

use std::f64::consts::PI;

use super::numpy::{Num, np_clip, np_clip_f32, np_sin, uniform};
use super::{continuous_action, reset_needed};
use crate::env::classic_state;
use crate::{Action, Env, EnvError, EnvRng, PhysicalState, Space, Step, seeded_rng};

const ID: &str = "Pendulum-v1";
const LAYOUT: &str = "[th, thdot]";

const MAX_SPEED: f64 = 8.0;
const MAX_TORQUE: f64 = 2.0;
const DT: f64 = 0.05;
const G: f64 = 10.0;
const M: f64 = 1.0;
const L: f64 = 1.0;

/// Pendulum-v1: swing a pendulum up and keep it upright with a torque in [-2, 2].
pub struct Pendulum {
    state: Option<[f64; 2]>,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl Pendulum {
    pub fn new() -> Self {
        let high = vec![1.0, 1.0, MAX_SPEED as f32];
        let low = high.iter().map(|x| -x).collect();
        Self {
            state: None,
            rng: seeded_rng(0),
            observation_space: Space::boxed(low, high),
            action_space: Space::uniform_box(-MAX_TORQUE as f32, MAX_TORQUE as f32, 1),
        }
    }

    /// `np.array([np.cos(theta), np.sin(theta), thetadot], dtype=np.float32)`
    fn obs([th, thdot]: [f64; 2]) -> Vec<f32> {
        vec![th.cos() as f32, th.sin() as f32, thdot as f32]
    }
}

impl Default for Pendulum {
    fn default() -> Self {
        Self::new()
    }
}

/// `((x + np.pi) % (2 * np.pi)) - np.pi`, with Python's floored `%`.
fn angle_normalize(x: Num) -> Num {
    ((x + Num::Py(PI)) % Num::Py(2.0 * PI)) - Num::Py(PI)
}

impl Env for Pendulum {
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
        // `uniform(low=-[pi, 1], high=[pi, 1])`
        let state = [
            uniform(&mut self.rng, -PI, PI),
            uniform(&mut self.rng, -1.0, 1.0),
        ];
        self.state = Some(state);
        Ok(Self::obs(state))
    }

    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let a = continuous_action(&self.action_space, ID, action)?[0];
        let [th, thdot] = self.state.ok_or_else(|| reset_needed(ID))?;
        use Num::{F32, F64, Py};
        let (th, thdot) = (F64(th), F64(thdot));

        // np.clip of a float32 array with Python-float bounds stays float32.
        let u = F32(np_clip_f32(a, -MAX_TORQUE as f32, MAX_TORQUE as f32));
        let costs =
            angle_normalize(th).squared() + Py(0.1) * thdot.squared() + Py(0.001) * u.squared();
        let newthdot =
            thdot + (Py(3.0 * G / (2.0 * L)) * np_sin(th) + Py(3.0 / (M * L * L)) * u) * Py(DT);
        let newthdot = np_clip(newthdot.to_f64(), -MAX_SPEED, MAX_SPEED);
        let newth = th + F64(newthdot) * Py(DT);

        let state = [newth.to_f64(), newthdot];
        self.state = Some(state);
        Ok(Step {
            obs: Self::obs(state),
            reward: (-costs).to_f64(),
            terminated: false,
            truncated: false,
        })
    }

    /// `[th, thdot]`; empty before the first reset.
    fn state(&self) -> Result<PhysicalState, EnvError> {
        Ok(PhysicalState::Classic {
            state: self.state.map(|s| s.to_vec()).unwrap_or_default(),
        })
    }

    fn set_state(&mut self, state: &PhysicalState) -> Result<Vec<f32>, EnvError> {
        let state = classic_state::<2>(ID, state, LAYOUT)?;
        self.state = Some(state);
        Ok(Self::obs(state))
    }
}
