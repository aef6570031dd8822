//! MountainCar-v0 (`gymnasium.envs.classic_control.mountain_car.MountainCarEnv`).
//!
//! State `[position, velocity]`, float64 throughout: `math.cos` of a float64, `np.clip` of the
//! velocity to ±0.07 and of the position to [-1.2, 0.6], and the velocity set to 0 when the car
//! hits the left wall moving left. Reward -1 every step; terminated once position ≥ 0.5 with
//! velocity ≥ 0.

use super::numpy::{np_clip, uniform};
use super::{discrete_action, reset_needed};
use crate::env::classic_state;
use crate::{Action, Env, EnvError, EnvRng, PhysicalState, Space, Step, seeded_rng};

const ID: &str = "MountainCar-v0";
const LAYOUT: &str = "[position, velocity]";

const MIN_POSITION: f64 = -1.2;
const MAX_POSITION: f64 = 0.6;
const MAX_SPEED: f64 = 0.07;
const GOAL_POSITION: f64 = 0.5;
const GOAL_VELOCITY: f64 = 0.0;
const FORCE: f64 = 0.001;
const GRAVITY: f64 = 0.0025;

/// MountainCar-v0: a car in a valley, three discrete actions (push left, none, push right).
pub struct MountainCar {
    state: Option<[f64; 2]>,
    rng: EnvRng,
    observation_space: Space,
    action_space: Space,
}

impl MountainCar {
    pub fn new() -> Self {
        Self {
            state: None,
            rng: seeded_rng(0),
            observation_space: Space::boxed(
                vec![MIN_POSITION as f32, -MAX_SPEED as f32],
                vec![MAX_POSITION as f32, MAX_SPEED as f32],
            ),
            action_space: Space::Discrete { n: 3 },
        }
    }

    fn obs(state: [f64; 2]) -> Vec<f32> {
        state.iter().map(|&x| x as f32).collect()
    }
}

impl Default for MountainCar {
    fn default() -> Self {
        Self::new()
    }
}

impl Env for MountainCar {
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
        let state = [uniform(&mut self.rng, -0.6, -0.4), 0.0];
        self.state = Some(state);
        Ok(Self::obs(state))
    }

    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let action = discrete_action(&self.action_space, ID, action)?;
        let [mut position, mut velocity] = self.state.ok_or_else(|| reset_needed(ID))?;
        // `velocity += (action - 1) * force + math.cos(3 * position) * (-gravity)`: the right-hand
        // side is summed first.
        velocity += (action as f64 - 1.0) * FORCE + (3.0 * position).cos() * (-GRAVITY);
        velocity = np_clip(velocity, -MAX_SPEED, MAX_SPEED);
        position += velocity;
        position = np_clip(position, MIN_POSITION, MAX_POSITION);
        if position == MIN_POSITION && velocity < 0.0 {
            velocity = 0.0;
        }
        let terminated = position >= GOAL_POSITION && velocity >= GOAL_VELOCITY;
        let state = [position, velocity];
        self.state = Some(state);
        Ok(Step {
            obs: Self::obs(state),
            reward: -1.0,
            terminated,
            truncated: false,
        })
    }

    /// `[position, velocity]`; empty before the first reset.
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
