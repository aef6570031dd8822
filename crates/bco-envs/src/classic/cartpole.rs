//! CartPole-v1 (`gymnasium.envs.classic_control.cartpole.CartPoleEnv`).
//!
//! State `[x, x_dot, theta, theta_dot]` (float64), explicit Euler with `tau = 0.02`; the
//! products and quotients are written in Gymnasium's order so they round identically
//! (`np.cos`/`np.sin` of a float64 are libm's; `np.square` is an exact `x * x` multiply).
//!
//! Terminated when |x| > 2.4 or |theta| > 12°. The reward is 1.0 on every step up to and
//! including the terminating one; stepping on after termination (Gymnasium only warns) gives
//! 0.0, as Gymnasium 1.4 does through `steps_beyond_terminated`.

use std::f64::consts::PI;

use super::numpy::uniform;
use super::{discrete_action, reset_needed};
use crate::env::classic_state;
use crate::{Action, Env, EnvError, EnvRng, PhysicalState, Space, Step, seeded_rng};

const ID: &str = "CartPole-v1";
const LAYOUT: &str = "[x, x_dot, theta, theta_dot]";

const GRAVITY: f64 = 9.8;
const MASSCART: f64 = 1.0;
const MASSPOLE: f64 = 0.1;
const TOTAL_MASS: f64 = MASSPOLE + MASSCART;
const LENGTH: f64 = 0.5;
const POLEMASS_LENGTH: f64 = MASSPOLE * LENGTH;
const FORCE_MAG: f64 = 10.0;
const TAU: f64 = 0.02;
/// `12 * 2 * math.pi / 360`
const THETA_THRESHOLD_RADIANS: f64 = 24.0 * PI / 360.0;
const X_THRESHOLD: f64 = 2.4;

/// CartPole-v1: balance a pole on a cart pushed left or right.
pub struct CartPole {
    state: Option<[f64; 4]>,
    /// Gymnasium's `steps_beyond_terminated`: `None` until the episode terminates.
    steps_beyond_terminated: Option<u64>,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl CartPole {
    pub fn new() -> Self {
        // Gymnasium 1.4 bounds the velocities with np.inf (float32 inf).
        let high = vec![
            (X_THRESHOLD * 2.0) as f32,
            f32::INFINITY,
            (THETA_THRESHOLD_RADIANS * 2.0) as f32,
            f32::INFINITY,
        ];
        let low = high.iter().map(|x| -x).collect();
        Self {
            state: None,
            steps_beyond_terminated: None,
            rng: seeded_rng(0),
            observation_space: Space::boxed(low, high),
            action_space: Space::Discrete { n: 2 },
        }
    }

    fn obs(state: [f64; 4]) -> Vec<f32> {
        state.iter().map(|&x| x as f32).collect()
    }
}

impl Default for CartPole {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for CartPole {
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
        let rng = &mut self.rng;
        let state: [f64; 4] = std::array::from_fn(|_| uniform(rng, -0.05, 0.05));
        self.state = Some(state);
        self.steps_beyond_terminated = None;
        Ok(Self::obs(state))
    }

    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let action = discrete_action(&self.action_space, ID, action)?;
        let [x, x_dot, theta, theta_dot] = self.state.ok_or_else(|| reset_needed(ID))?;
        let force = if action == 1 { FORCE_MAG } else { -FORCE_MAG };
        let costheta = theta.cos();
        let sintheta = theta.sin();
        let temp = (force + POLEMASS_LENGTH * (theta_dot * theta_dot) * sintheta) / TOTAL_MASS;
        let thetaacc = (GRAVITY * sintheta - costheta * temp)
            / (LENGTH * (4.0 / 3.0 - MASSPOLE * (costheta * costheta) / TOTAL_MASS));
        let xacc = temp - POLEMASS_LENGTH * thetaacc * costheta / TOTAL_MASS;

        // kinematics_integrator == "euler"
        let x = x + TAU * x_dot;
        let x_dot = x_dot + TAU * xacc;
        let theta = theta + TAU * theta_dot;
        let theta_dot = theta_dot + TAU * thetaacc;
        let state = [x, x_dot, theta, theta_dot];
        self.state = Some(state);

        // Gymnasium's four comparisons, not `!range.contains()`: a NaN state is not terminated.
        #[allow(clippy::manual_range_contains)]
        let terminated = x < -X_THRESHOLD
            || x > X_THRESHOLD
            || theta < -THETA_THRESHOLD_RADIANS
            || theta > THETA_THRESHOLD_RADIANS;
        let reward = if !terminated {
            1.0
        } else if let Some(n) = self.steps_beyond_terminated.as_mut() {
            *n += 1;
            0.0
        } else {
            self.steps_beyond_terminated = Some(0);
            1.0
        };
        Ok(Step {
            obs: Self::obs(state),
            reward,
            terminated,
            truncated: false,
        })
    }

    /// `[x, x_dot, theta, theta_dot]`; empty before the first reset.
    fn state(&self) -> Result<PhysicalState, EnvError> {
        Ok(PhysicalState::Classic {
            state: self.state.map(|s| s.to_vec()).unwrap_or_default(),
        })
    }

    /// Installs the state and, as a reset would, forgets an earlier termination.
    fn set_state(&mut self, state: &PhysicalState) -> Result<Vec<f32>, EnvError> {
        let state = classic_state::<4>(ID, state, LAYOUT)?;
        self.state = Some(state);
        self.steps_beyond_terminated = None;
        Ok(Self::obs(state))
    }
}
