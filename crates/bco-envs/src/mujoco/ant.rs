//! Ant-v5 (`gymnasium.envs.mujoco.ant_v5.AntEnv`, defaults).
//!
//! `ant.xml`, `frame_skip` 5 (`dt` 0.05). Observation `qpos[2:]` + `qvel` +
//! `clip(cfrc_ext[1:], -1, 1)` flattened (13 + 14 + 13 * 6 = 105; float64 in Gymnasium,
//! `Box(-inf, inf)`). Reward, all float64 except the float32 control cost:
//! `(x_velocity + healthy_reward) - (ctrl_cost + contact_cost)` with
//! - `x_velocity = (xpos[1][0] after - xpos[1][0] before) / dt`: the torso's (main body 1) frame
//!   position, which after `mj_step` is that of the last substep's *start* (kinematics run
//!   before the integration), not `qpos[0]`;
//! - `healthy_reward = is_healthy * 1.0`: 0 on the step that ends unhealthy;
//! - `ctrl_cost = 0.5 * np.sum(np.square(action))` in float32 (NEP 50), widened when added;
//! - `contact_cost = 5e-4 * np.sum(np.square(clip(cfrc_ext, -1, 1)))` over *all* `nbody` rows
//!   (the world body's included, unlike the observation), NumPy's pairwise float64 sum.
//!
//! Healthy: every `qpos` and `qvel` finite and `0.2 <= qpos[2] <= 1.0` (inclusive);
//! terminates when not healthy. Reset: `qpos = init_qpos + U(-0.1, 0.1)`,
//! `qvel = init_qvel + 0.1 * N(0, 1)`.

use super::locomotion::{ctrl_item, f64_item};
use super::{Locomotion, ResetNoise, RewardTerms, Sim, StepTerms, Task, control_cost, np_sum_f64};
use crate::Info;

/// `main_body`: the torso.
const MAIN_BODY: usize = 1;
const FORWARD_REWARD_WEIGHT: f64 = 1.0;
const CTRL_COST_WEIGHT: f64 = 0.5;
const CONTACT_COST_WEIGHT: f64 = 5e-4;
const HEALTHY_REWARD: f64 = 1.0;
const HEALTHY_Z_RANGE: (f64, f64) = (0.2, 1.0);
const CONTACT_FORCE_RANGE: (f64, f64) = (-1.0, 1.0);
const RESET_NOISE_SCALE: f64 = 0.1;

/// Ant-v5: walk forward on a four-legged body with eight joint torques in [-1, 1].
pub type Ant = Locomotion<AntV5>;

/// What Ant-v5 has of its own.
pub enum AntV5 {}

fn clip_force(f: f64) -> f64 {
    f.clamp(CONTACT_FORCE_RANGE.0, CONTACT_FORCE_RANGE.1)
}

/// `5e-4 * np.sum(np.square(np.clip(cfrc_ext, -1, 1)))`, float64.
fn contact_cost(sim: &Sim) -> f64 {
    let squares: Vec<f64> = sim
        .cfrc_ext()
        .iter()
        .flatten()
        .map(|&f| {
            let c = clip_force(f);
            c * c
        })
        .collect();
    CONTACT_COST_WEIGHT * np_sum_f64(&squares)
}

fn is_healthy(sim: &Sim) -> bool {
    let (qpos, qvel) = (sim.qpos(), sim.qvel());
    qpos.iter().chain(qvel).all(|x| x.is_finite())
        && HEALTHY_Z_RANGE.0 <= qpos[2]
        && qpos[2] <= HEALTHY_Z_RANGE.1
}

impl Task for AntV5 {
    const ID: &'static str = "Ant-v5";
    const XML: &'static str = "ant.xml";
    const FRAME_SKIP: usize = 5;
    /// The observation and the contact cost read `cfrc_ext`.
    const CONTACT_FORCES: bool = true;
    const RESET_NOISE: ResetNoise = ResetNoise::UniformNormal(RESET_NOISE_SCALE);

    /// `np.concatenate((qpos[2:], qvel, contact_forces[1:].flatten()))`.
    fn obs_values(sim: &Sim) -> impl Iterator<Item = f64> {
        let forces = sim.cfrc_ext()[1..].iter().flatten().map(|&f| clip_force(f));
        sim.qpos()[2..]
            .iter()
            .chain(sim.qvel())
            .copied()
            .chain(forces)
    }

    /// `data.xpos[main_body][:2]`.
    fn xy_position(sim: &Sim) -> [f64; 2] {
        let xpos = sim.body_xpos(MAIN_BODY);
        [xpos[0], xpos[1]]
    }

    /// `(forward_reward + healthy_reward) - (ctrl_cost + contact_cost)`; terminates when not
    /// healthy.
    fn reward(sim: &Sim, x_velocity: f64, action: &[f32]) -> (f64, bool, RewardTerms) {
        let healthy = is_healthy(sim);
        let forward_reward = x_velocity * FORWARD_REWARD_WEIGHT;
        let healthy_reward = if healthy { HEALTHY_REWARD } else { 0.0 };
        let rewards = forward_reward + healthy_reward;
        let ctrl_cost = control_cost(CTRL_COST_WEIGHT, action);
        let contact_cost = contact_cost(sim);
        let costs = f64::from(ctrl_cost) + contact_cost;
        let terms = RewardTerms {
            forward: forward_reward,
            ctrl_cost,
            contact_cost,
            healthy_reward,
        };
        (rewards - costs, !healthy, terms)
    }

    /// `x_position`, `y_position` (`qpos[0]`, `qpos[1]`: the free joint's, not the torso
    /// frame's the velocities come from) and `distance_from_origin` (`np.linalg.norm` of both:
    /// `sqrt(x * x + y * y)`, its dot-product path); a step's adds `x_velocity`, `y_velocity`,
    /// `reward_forward`, `reward_ctrl`, `reward_contact`, `reward_survive`.
    fn info(sim: &Sim, step: Option<&StepTerms>) -> Info {
        let (x, y) = (sim.qpos()[0], sim.qpos()[1]);
        let mut info = vec![
            f64_item("x_position", x),
            f64_item("y_position", y),
            f64_item("distance_from_origin", (x * x + y * y).sqrt()),
        ];
        if let Some(s) = step {
            info.extend([
                f64_item("x_velocity", s.x_velocity),
                f64_item("y_velocity", s.y_velocity),
                f64_item("reward_forward", s.reward.forward),
                ctrl_item(s.reward.ctrl_cost),
                f64_item("reward_contact", -s.reward.contact_cost),
                f64_item("reward_survive", s.reward.healthy_reward),
            ]);
        }
        info
    }
}
