//! Hopper-v5 and Walker2d-v5 (`gymnasium.envs.mujoco.{hopper_v5.HopperEnv,
//! walker2d_v5.Walker2dEnv}`, defaults): the planar walkers that differ only in the model and
//! the health check.
//!
//! `frame_skip` 4 (`dt` 0.008). Observation `qpos[1:]` + `np.clip(qvel, -10, 10)` (float64 in
//! Gymnasium, `Box(-inf, inf)`). Reward `(x_velocity + healthy_reward) - ctrl_cost` with
//! `x_velocity = (qpos[0] after - qpos[0] before) / dt` (float64, times the weight 1.0),
//! `healthy_reward = is_healthy * 1.0` (0 on the step that ends unhealthy) and
//! `ctrl_cost = 1e-3 * np.sum(np.square(action))`, float32 (NEP 50; the weight rounded to
//! float32), widened only when it is subtracted. Terminates when not healthy. Reset:
//! `qpos = init_qpos + U(-5e-3, 5e-3)`, `qvel = init_qvel + U(-5e-3, 5e-3)` (uniform on both,
//! unlike HalfCheetah and Ant).

use super::locomotion::{ctrl_item, f64_item};
use super::{Locomotion, ResetNoise, RewardTerms, Sim, StepTerms, Task, control_cost};
use crate::{Info, InfoItem, InfoKind};

const FRAME_SKIP: usize = 4;
const FORWARD_REWARD_WEIGHT: f64 = 1.0;
const CTRL_COST_WEIGHT: f64 = 1e-3;
const HEALTHY_REWARD: f64 = 1.0;
const RESET_NOISE_SCALE: f64 = 5e-3;
const VELOCITY_CLIP: f64 = 10.0;

/// What tells one planar walker from another.
pub trait PlanarSpec: Send + 'static {
    const ID: &'static str;
    const XML: &'static str;
    /// The type of `info["reward_survive"]`: a Python float where `is_healthy` is a Python
    /// bool (Hopper's `all(...)`), `np.float64` where it is an `np.bool_` (Walker2d's `and`).
    const SURVIVE_KIND: InfoKind;
    /// `is_healthy` from the float64 `qpos` and `qvel`.
    fn is_healthy(qpos: &[f64], qvel: &[f64]) -> bool;
}

/// Hopper-v5: `hopper.xml`, three joint torques in [-1, 1].
pub enum HopperV5 {}

impl PlanarSpec for HopperV5 {
    const ID: &'static str = "Hopper-v5";
    const XML: &'static str = "hopper.xml";
    const SURVIVE_KIND: InfoKind = InfoKind::Float;

    /// Every value of `state_vector()[2:]` (`qpos[2:]`, then `qvel`) strictly inside
    /// (-100, 100) (so not NaN), `0.7 < qpos[1] < inf` and `-0.2 < qpos[2] < 0.2`.
    fn is_healthy(qpos: &[f64], qvel: &[f64]) -> bool {
        let (z, angle) = (qpos[1], qpos[2]);
        let healthy_state = qpos[2..]
            .iter()
            .chain(qvel)
            .all(|&s| -100.0 < s && s < 100.0);
        healthy_state && 0.7 < z && z < f64::INFINITY && -0.2 < angle && angle < 0.2
    }
}

/// Walker2d-v5: `walker2d_v5.xml`, six joint torques in [-1, 1].
pub enum Walker2dV5 {}

impl PlanarSpec for Walker2dV5 {
    const ID: &'static str = "Walker2d-v5";
    const XML: &'static str = "walker2d_v5.xml";
    const SURVIVE_KIND: InfoKind = InfoKind::Float64;

    /// `0.8 < qpos[1] < 2.0` and `-1.0 < qpos[2] < 1.0` (no check on the velocities).
    fn is_healthy(qpos: &[f64], _qvel: &[f64]) -> bool {
        let (z, angle) = (qpos[1], qpos[2]);
        0.8 < z && z < 2.0 && -1.0 < angle && angle < 1.0
    }
}

/// Hopper-v5.
pub type Hopper = Planar<HopperV5>;
/// Walker2d-v5.
pub type Walker2d = Planar<Walker2dV5>;
/// A planar walker of Gymnasium v5.
pub type Planar<S> = Locomotion<S>;

/// What the planar walkers share beyond [`Locomotion`].
impl<S: PlanarSpec> Task for S {
    const ID: &'static str = <S as PlanarSpec>::ID;
    const XML: &'static str = <S as PlanarSpec>::XML;
    const FRAME_SKIP: usize = FRAME_SKIP;
    const RESET_NOISE: ResetNoise = ResetNoise::Uniform(RESET_NOISE_SCALE);

    /// `np.concatenate((qpos[1:], np.clip(qvel, -10, 10)))`.
    fn obs_values(sim: &Sim) -> impl Iterator<Item = f64> {
        let qvel = sim
            .qvel()
            .iter()
            .map(|&v| v.clamp(-VELOCITY_CLIP, VELOCITY_CLIP));
        sim.qpos()[1..].iter().copied().chain(qvel)
    }

    /// `(forward_reward + healthy_reward) - ctrl_cost`; terminates when not healthy.
    fn reward(sim: &Sim, x_velocity: f64, action: &[f32]) -> (f64, bool, RewardTerms) {
        let healthy = S::is_healthy(sim.qpos(), sim.qvel());
        let forward_reward = FORWARD_REWARD_WEIGHT * x_velocity;
        let healthy_reward = if healthy { HEALTHY_REWARD } else { 0.0 };
        let ctrl_cost = control_cost(CTRL_COST_WEIGHT, action);
        let terms = RewardTerms {
            forward: forward_reward,
            ctrl_cost,
            healthy_reward,
            ..RewardTerms::default()
        };
        (
            (forward_reward + healthy_reward) - f64::from(ctrl_cost),
            !healthy,
            terms,
        )
    }

    /// `x_position` and `z_distance_from_origin` (`qpos[1] - init_qpos[1]`); a step's adds
    /// `x_velocity`, `reward_forward`, `reward_ctrl`, `reward_survive`.
    fn info(sim: &Sim, step: Option<&StepTerms>) -> Info {
        let qpos = sim.qpos();
        let mut info = vec![
            f64_item("x_position", qpos[0]),
            f64_item("z_distance_from_origin", qpos[1] - sim.init_qpos[1]),
        ];
        if let Some(s) = step {
            info.extend([
                f64_item("x_velocity", s.x_velocity),
                f64_item("reward_forward", s.reward.forward),
                ctrl_item(s.reward.ctrl_cost),
                InfoItem {
                    key: "reward_survive",
                    value: s.reward.healthy_reward,
                    kind: S::SURVIVE_KIND,
                },
            ]);
        }
        info
    }
}
