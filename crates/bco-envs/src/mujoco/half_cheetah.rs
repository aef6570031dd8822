//! HalfCheetah-v5 (`gymnasium.envs.mujoco.half_cheetah_v5.HalfCheetahEnv`, defaults).
//!
//! `half_cheetah.xml`, `frame_skip` 5 (`dt` 0.05). Observation `qpos[1:]` + `qvel` (17;
//! float64 in Gymnasium, `Box(-inf, inf)`). Reward `x_velocity - ctrl_cost` with
//! `x_velocity = (qpos[0] after - qpos[0] before) / dt` (float64, times the weight 1.0) and
//! `ctrl_cost = 0.1 * np.sum(np.square(action))`, which is float32 for a float32 action
//! (NEP 50) and is widened only when it is subtracted. Never terminates. Reset:
//! `qpos = init_qpos + U(-0.1, 0.1)`, `qvel = init_qvel + 0.1 * N(0, 1)`.

use super::locomotion::{ctrl_item, f64_item};
use super::{Locomotion, ResetNoise, RewardTerms, Sim, StepTerms, Task, control_cost};
use crate::Info;

const FORWARD_REWARD_WEIGHT: f64 = 1.0;
const CTRL_COST_WEIGHT: f64 = 0.1;
const RESET_NOISE_SCALE: f64 = 0.1;

/// HalfCheetah-v5: run forward on a planar cheetah with six joint torques in [-1, 1].
pub type HalfCheetah = Locomotion<HalfCheetahV5>;

/// What HalfCheetah-v5 has of its own.
pub enum HalfCheetahV5 {}

impl Task for HalfCheetahV5 {
    const ID: &'static str = "HalfCheetah-v5";
    const XML: &'static str = "half_cheetah.xml";
    const FRAME_SKIP: usize = 5;
    const RESET_NOISE: ResetNoise = ResetNoise::UniformNormal(RESET_NOISE_SCALE);

    /// `np.concatenate((qpos[1:], qvel))`.
    fn obs_values(sim: &Sim) -> impl Iterator<Item = f64> {
        sim.qpos()[1..].iter().chain(sim.qvel()).copied()
    }

    /// `forward_reward - ctrl_cost`; never terminates.
    fn reward(_sim: &Sim, x_velocity: f64, action: &[f32]) -> (f64, bool, RewardTerms) {
        let forward_reward = FORWARD_REWARD_WEIGHT * x_velocity;
        let ctrl_cost = control_cost(CTRL_COST_WEIGHT, action);
        let terms = RewardTerms {
            forward: forward_reward,
            ctrl_cost,
            ..RewardTerms::default()
        };
        (forward_reward - f64::from(ctrl_cost), false, terms)
    }

    /// `x_position` (`qpos[0]`); a step's adds `x_velocity`, `reward_forward`, `reward_ctrl`.
    fn info(sim: &Sim, step: Option<&StepTerms>) -> Info {
        let mut info = vec![f64_item("x_position", sim.qpos()[0])];
        if let Some(s) = step {
            info.extend([
                f64_item("x_velocity", s.x_velocity),
                f64_item("reward_forward", s.reward.forward),
                ctrl_item(s.reward.ctrl_cost),
            ]);
        }
        info
    }
}
