//! [`Sim`]: a MuJoCo model and its data, stepped as Gymnasium's `MujocoEnv`.
//!
//! This module is private to `mujoco`: `Sim` is `pub` only so that the public
//! [`Task`](super::Task) can name it in its methods, and nothing outside this crate can (which
//! seals `Task`).

use mujoco_rs::wrappers::{MjData, MjModel};

use super::model_path;
use crate::{EnvError, EnvRng, PhysicalState};

/// The noise of an env's `reset_model` around `init_qpos` and `init_qvel`, of a scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ResetNoise {
    /// `init_qpos + U(-scale, scale)`, `init_qvel + scale * N(0, 1)` (HalfCheetah-v5, Ant-v5).
    UniformNormal(f64),
    /// `init_qpos + U(-scale, scale)`, `init_qvel + U(-scale, scale)` (Hopper-v5, Walker2d-v5).
    Uniform(f64),
}

/// Stop MuJoCo's default log handler from appending every warning to `MUJOCO_LOG.TXT` in the
/// working directory, and print each distinct warning once per process (the model XMLs use
/// the deprecated `settotalmass`, so every load warns; Python's warnings filter shows
/// Gymnasium's users that once too, where each evaluation here would repeat it).
fn no_log_file() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let mut config = mujoco_rs::wrappers::log_config();
        config.set_logto_file(false);
        // SAFETY: MuJoCo's global log configuration and warning handler are only written
        // here, once, before the first model this crate loads; `Once` makes concurrent first
        // loads wait for it.
        unsafe {
            mujoco_rs::wrappers::set_log_config(config);
            mujoco_rs::mujoco_c::mju_user_warning = Some(warn_once);
        }
    });
}

/// MuJoCo's warning handler: each distinct message to stderr once.
unsafe extern "C" fn warn_once(msg: *const std::os::raw::c_char) {
    use std::io::Write;
    static SEEN: std::sync::Mutex<std::collections::BTreeSet<String>> =
        std::sync::Mutex::new(std::collections::BTreeSet::new());
    if msg.is_null() {
        return;
    }
    // SAFETY: MuJoCo passes a NUL-terminated message that lives for the call.
    let text = unsafe { std::ffi::CStr::from_ptr(msg) }
        .to_string_lossy()
        .into_owned();
    if let Ok(mut seen) = SEEN.lock()
        && seen.insert(text.clone())
    {
        // Never panic across the FFI boundary: a failed write is dropped.
        let _ = writeln!(std::io::stderr(), "MuJoCo warning: {text}");
    }
}

/// A MuJoCo model and its data, stepped as Gymnasium's `MujocoEnv`.
pub struct Sim {
    pub(super) data: MjData<Box<MjModel>>,
    frame_skip: usize,
    /// Call `mj_rnePostConstraint` after stepping (see [`Sim::without_contact_forces`]).
    contact_forces: bool,
    /// `init_qpos`/`init_qvel`: the data's `qpos`/`qvel` right after loading.
    pub init_qpos: Vec<f64>,
    pub init_qvel: Vec<f64>,
}

impl Sim {
    /// Load `xml` from [`models_dir`].
    pub fn load(id: &str, xml: &str, frame_skip: usize) -> Result<Self, EnvError> {
        let path = model_path(id, xml)?;
        no_log_file();
        let model = MjModel::from_xml(&path).map_err(|e| EnvError::Unavailable {
            id: id.to_string(),
            why: format!("MuJoCo cannot load {}: {e}", path.display()),
        })?;
        let data = MjData::new(Box::new(model));
        let init_qpos = data.qpos().to_vec();
        let init_qvel = data.qvel().to_vec();
        Ok(Self {
            data,
            frame_skip,
            contact_forces: true,
            init_qpos,
            init_qvel,
        })
    }

    /// Skip the `mj_rnePostConstraint` that Gymnasium calls after every step, for envs whose
    /// observation and reward never read what it computes (`cacc`, `cfrc_int`, `cfrc_ext`):
    /// it writes only those outputs, which the next `mj_step` recomputes from scratch, so
    /// nothing observable changes (the fixture tests replay bit for bit) and a step costs
    /// less.
    pub fn without_contact_forces(mut self) -> Self {
        self.contact_forces = false;
        self
    }

    pub fn nq(&self) -> usize {
        self.init_qpos.len()
    }

    pub fn nv(&self) -> usize {
        self.init_qvel.len()
    }

    /// `model.opt.timestep * frame_skip`
    pub fn dt(&self) -> f64 {
        self.data.model().ffi().opt.timestep * self.frame_skip as f64
    }

    /// `model.actuator_ctrlrange.astype(np.float32).T`: (low, high).
    pub fn ctrl_bounds(&self) -> (Vec<f32>, Vec<f32>) {
        let range = self.data.model().actuator_ctrlrange();
        (
            range.iter().map(|r| r[0] as f32).collect(),
            range.iter().map(|r| r[1] as f32).collect(),
        )
    }

    pub fn qpos(&self) -> &[f64] {
        self.data.qpos()
    }

    pub fn qvel(&self) -> &[f64] {
        self.data.qvel()
    }

    /// `data.xpos[body]`: the body frame's Cartesian position (of the last `mj_kinematics`,
    /// which in `mj_step` runs before the integration).
    pub fn body_xpos(&self, body: usize) -> [f64; 3] {
        self.data.xpos()[body]
    }

    /// `data.cfrc_ext`: `nbody` rows of 6 (filled by `mj_rnePostConstraint`).
    pub fn cfrc_ext(&self) -> &[[f64; 6]] {
        self.data.cfrc_ext()
    }

    /// `mj_resetData`, then Gymnasium's `set_state`: copy `qpos`, `qvel`, then `mj_forward`.
    /// The lengths must be `nq` and `nv` (checked by [`Sim::check_state`]).
    pub fn reset_to(&mut self, qpos: &[f64], qvel: &[f64]) {
        self.data.reset();
        self.data.qpos_mut().copy_from_slice(qpos);
        self.data.qvel_mut().copy_from_slice(qvel);
        self.data.forward();
    }

    /// `init_qpos` and `init_qvel` plus `noise`: Gymnasium's `reset_model` draws
    /// (`np_random.uniform` per qpos, then `np_random.standard_normal` or `np_random.uniform`
    /// per qvel), from our own generator.
    pub fn noisy_init(&self, rng: &mut EnvRng, noise: ResetNoise) -> (Vec<f64>, Vec<f64>) {
        use rand_distr::{Distribution, StandardNormal};
        match noise {
            ResetNoise::UniformNormal(scale) => {
                let qpos = uniform_around(rng, &self.init_qpos, scale);
                let qvel = self
                    .init_qvel
                    .iter()
                    .map(|&v| {
                        let z: f64 = StandardNormal.sample(rng);
                        v + scale * z
                    })
                    .collect();
                (qpos, qvel)
            }
            ResetNoise::Uniform(scale) => {
                let qpos = uniform_around(rng, &self.init_qpos, scale);
                let qvel = uniform_around(rng, &self.init_qvel, scale);
                (qpos, qvel)
            }
        }
    }

    /// `do_simulation(action, frame_skip)`: `data.ctrl[:] = action`, `frame_skip` times
    /// `mj_step`, then `mj_rnePostConstraint` (unless [`Sim::without_contact_forces`]).
    pub fn do_simulation(&mut self, action: &[f32]) {
        for (c, &a) in self.data.ctrl_mut().iter_mut().zip(action) {
            *c = f64::from(a);
        }
        for _ in 0..self.frame_skip {
            self.data.step();
        }
        if self.contact_forces {
            self.data.rne_post_constraint();
        }
    }

    /// The `{qpos, qvel}` state.
    pub fn state(&self) -> PhysicalState {
        PhysicalState::Mujoco {
            qpos: self.qpos().to_vec(),
            qvel: self.qvel().to_vec(),
        }
    }

    /// `qpos` and `qvel` of a state given as `{qpos, qvel}` of the model's sizes.
    pub fn check_state<'a>(
        &self,
        id: &str,
        state: &'a PhysicalState,
    ) -> Result<(&'a [f64], &'a [f64]), EnvError> {
        match state {
            PhysicalState::Mujoco { qpos, qvel } => {
                for (got, expected, layout) in [
                    (qpos.len(), self.nq(), "qpos: the model's nq positions"),
                    (qvel.len(), self.nv(), "qvel: the model's nv velocities"),
                ] {
                    if got != expected {
                        return Err(EnvError::WrongStateLength {
                            env: id.to_string(),
                            expected,
                            got,
                            layout,
                        });
                    }
                }
                Ok((qpos, qvel))
            }
            PhysicalState::Classic { .. } | PhysicalState::Replay { .. } => {
                Err(EnvError::WrongStateKind {
                    env: id.to_string(),
                    expected: "{\"qpos\": [...], \"qvel\": [...]}",
                })
            }
        }
    }
}

/// `init + np_random.uniform(-scale, scale, size)`: one draw per value, in order.
fn uniform_around(rng: &mut EnvRng, init: &[f64], scale: f64) -> Vec<f64> {
    use rand::Rng;
    init.iter()
        .map(|&q| q + (-scale + (scale - -scale) * rng.random::<f64>()))
        .collect()
}
