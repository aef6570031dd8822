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

use super::{Locomotion, ResetNoise, Sim, Task, control_cost, np_sum_f64};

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

    /// `np.concatenate((qpos[2:], qvel, contact_forces[1:].flatten()))`, rounded to float32.
    fn obs(sim: &Sim) -> Vec<f32> {
        let forces = sim.cfrc_ext()[1..].iter().flatten().map(|&f| clip_force(f));
        sim.qpos()[2..]
            .iter()
            .chain(sim.qvel())
            .copied()
            .chain(forces)
            .map(|x| x as f32)
            .collect()
    }

    /// `data.xpos[main_body][0]`.
    fn x_position(sim: &Sim) -> f64 {
        sim.body_xpos(MAIN_BODY)[0]
    }

    /// `(forward_reward + healthy_reward) - (ctrl_cost + contact_cost)`; terminates when not
    /// healthy.
    fn reward(sim: &Sim, x_velocity: f64, action: &[f32]) -> (f64, bool) {
        let healthy = is_healthy(sim);
        let forward_reward = x_velocity * FORWARD_REWARD_WEIGHT;
        let healthy_reward = if healthy { HEALTHY_REWARD } else { 0.0 };
        let rewards = forward_reward + healthy_reward;
        let costs = f64::from(control_cost(CTRL_COST_WEIGHT, action)) + contact_cost(sim);
        (rewards - costs, !healthy)
    }
}
