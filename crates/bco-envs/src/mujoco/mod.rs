//! Gymnasium 1.4's MuJoCo environments (feature `mujoco`), exact to the bit.
//!
//! The physics is the MuJoCo C library 3.17.0 itself (through `mujoco-rs`), the one the
//! `mujoco==3.17.0` Python wheel ships and Gymnasium calls, on the model XMLs Gymnasium 1.4
//! ships. `tools/setup_mujoco.sh` puts both under `third_party/mujoco/`; from the same
//! `{qpos, qvel}` and the same actions each env gives the observations, float64 rewards and
//! flags Gymnasium gives (`tests/mujoco_fixtures.rs` replays recorded Gymnasium episodes).
//!
//! What this module reproduces of `gymnasium.envs.mujoco.mujoco_env.MujocoEnv`:
//! - `step`: `data.ctrl[:] = action` (the float32 action widened, *not* clipped: MuJoCo clamps
//!   it to `ctrlrange` inside `mj_step` since the actuators are `ctrllimited`), `frame_skip`
//!   calls of `mj_step`, then `mj_rnePostConstraint` (which fills `cfrc_ext`; only Ant reads
//!   it, so the others skip the call: see `Sim::without_contact_forces`).
//! - `dt = model.opt.timestep * frame_skip`.
//! - the action space: `model.actuator_ctrlrange` cast to float32.
//! - `set_state(qpos, qvel)`: copy both, then `mj_forward`. Here `Env::set_state` first does
//!   `mj_resetData`, as Gymnasium's `reset()` does before its `set_state`: the result is
//!   Gymnasium's `reset()` followed by `set_state(qpos, qvel)`, and depends on nothing else
//!   (MuJoCo's solver warm start, the time and the controls are reset too).
//! - `reset`: `mj_resetData`, then the env's `reset_model` noise from our own [`EnvRng`]
//!   (same distributions as Gymnasium's `np_random`, not the same draws).
//!
//! Gymnasium's MuJoCo observations are float64; ours are float32, their values rounded
//! (`state()` gives the exact float64 `qpos`/`qvel`).
//!
//! Where the files are: the library is found through the rpath `build.rs` sets (or the
//! dynamic loader's usual search); the model XMLs in `$BCO_MUJOCO_MODELS` if set, else in
//! `third_party/mujoco/models` of the workspace this crate was built from.

mod ant;
mod half_cheetah;
mod planar;

pub use ant::Ant;
pub use half_cheetah::HalfCheetah;
pub use planar::{Hopper, HopperV5, Planar, PlanarSpec, Walker2d, Walker2dV5};

use std::path::PathBuf;

use mujoco_rs::wrappers::{MjData, MjModel};

use crate::{EnvError, EnvRng, PhysicalState};

/// The model directory: `$BCO_MUJOCO_MODELS`, else the workspace's `third_party/mujoco/models`.
pub fn models_dir() -> PathBuf {
    match std::env::var_os("BCO_MUJOCO_MODELS") {
        Some(dir) => PathBuf::from(dir),
        None => PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../third_party/mujoco/models"
        )),
    }
}

/// Whether `xml` is present in [`models_dir`], or the error that says how to get it.
pub(crate) fn model_path(id: &str, xml: &str) -> Result<PathBuf, EnvError> {
    let path = models_dir().join(xml);
    if path.is_file() {
        Ok(path)
    } else {
        Err(EnvError::Unavailable {
            id: id.to_string(),
            why: format!(
                "the MuJoCo model {} is missing: run tools/setup_mujoco.sh \
                 (or point BCO_MUJOCO_MODELS at a directory holding Gymnasium 1.4's {xml})",
                path.display()
            ),
        })
    }
}

/// The model XML of each MuJoCo id here.
const MODELS: &[(&str, &str)] = &[
    ("HalfCheetah-v5", "half_cheetah.xml"),
    ("Ant-v5", "ant.xml"),
    ("Hopper-v5", "hopper.xml"),
    ("Walker2d-v5", "walker2d_v5.xml"),
];

/// For a MuJoCo id, whether its model XML is there ([`EnvError::Unavailable`] if not); `Ok`
/// for any other id. [`crate::make`] calls it before making the env.
pub fn check_available(id: &str) -> Result<(), EnvError> {
    match MODELS.iter().find(|(i, _)| *i == id) {
        Some((id, xml)) => model_path(id, xml).map(|_| ()),
        None => Ok(()),
    }
}

/// The frame skip of each MuJoCo id here (Gymnasium's `frame_skip`).
const FRAME_SKIPS: &[(&str, usize)] = &[
    ("HalfCheetah-v5", 5),
    ("Ant-v5", 5),
    ("Hopper-v5", 4),
    ("Walker2d-v5", 4),
];

/// Whether `id` is one of the MuJoCo envs here.
pub fn is_mujoco(id: &str) -> bool {
    MODELS.iter().any(|(i, _)| *i == id)
}

/// For `bco bench`: seconds that `steps` env steps of `id` cost in raw MuJoCo, with nothing of
/// the env around them. Loads the model, then per step copies the next of `actions` (cycled)
/// into `ctrl` and calls `mj_step` `frame_skip` times; every `episode_len` steps `mj_resetData`.
pub fn time_bare_mj_steps(
    id: &str,
    actions: &[Vec<f32>],
    steps: usize,
    episode_len: usize,
) -> Result<f64, EnvError> {
    let unknown = || EnvError::Unavailable {
        id: id.to_string(),
        why: "not a MuJoCo env".to_string(),
    };
    let (_, xml) = MODELS.iter().find(|(i, _)| *i == id).ok_or_else(unknown)?;
    let (_, frame_skip) = FRAME_SKIPS
        .iter()
        .find(|(i, _)| *i == id)
        .ok_or_else(unknown)?;
    let mut sim = Sim::load(id, xml, *frame_skip)?;
    let data = &mut sim.data;
    let start = std::time::Instant::now();
    for i in 0..steps {
        if episode_len > 0 && i % episode_len == 0 {
            data.reset();
        }
        for (c, &a) in data.ctrl_mut().iter_mut().zip(&actions[i % actions.len()]) {
            *c = f64::from(a);
        }
        for _ in 0..*frame_skip {
            data.step();
        }
        std::hint::black_box(data.qpos());
    }
    Ok(start.elapsed().as_secs_f64())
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
pub(crate) struct Sim {
    data: MjData<Box<MjModel>>,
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

    /// `init_qpos + U(-scale, scale)` and `init_qvel + scale * N(0, 1)`: the reset noise of
    /// HalfCheetah-v5 and Ant-v5 (`np_random.uniform` per qpos, then
    /// `np_random.standard_normal` per qvel).
    pub fn noisy_init(&self, rng: &mut EnvRng, scale: f64) -> (Vec<f64>, Vec<f64>) {
        use rand::Rng;
        use rand_distr::{Distribution, StandardNormal};
        let qpos = self
            .init_qpos
            .iter()
            .map(|&q| q + (-scale + (scale - -scale) * rng.random::<f64>()))
            .collect();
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

    /// `init_qpos + U(-scale, scale)` and `init_qvel + U(-scale, scale)`: the reset noise of
    /// Hopper-v5 and Walker2d-v5 (`np_random.uniform` per qpos, then per qvel).
    pub fn uniform_init(&self, rng: &mut EnvRng, scale: f64) -> (Vec<f64>, Vec<f64>) {
        use rand::Rng;
        let mut noisy = |init: &[f64]| -> Vec<f64> {
            init.iter()
                .map(|&q| q + (-scale + (scale - -scale) * rng.random::<f64>()))
                .collect()
        };
        let qpos = noisy(&self.init_qpos);
        let qvel = noisy(&self.init_qvel);
        (qpos, qvel)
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
            PhysicalState::Classic { .. } => Err(EnvError::WrongStateKind {
                env: id.to_string(),
                expected: "{\"qpos\": [...], \"qvel\": [...]}",
            }),
        }
    }
}

/// `np.sum` of a float32 array, as NumPy 2 computes it: NumPy's pairwise sum
/// (`FLOAT_pairwise_sum`: a plain loop below 8 elements, 8 accumulators up to 128, halves
/// beyond), all in float32. (Checked against NumPy 2.4 on lengths 3 to 300; for an action of
/// 6 values it is the plain left-to-right sum, for 8 values the tree
/// `((a0 + a1) + (a2 + a3)) + ((a4 + a5) + (a6 + a7))`.)
pub(crate) fn np_sum_f32(a: &[f32]) -> f32 {
    pairwise_sum(a)
}

/// `np.sum` of a float64 array (`DOUBLE_pairwise_sum`, the same scheme as [`np_sum_f32`]).
/// A C-contiguous 2-D array such as `cfrc_ext` is summed as its flattened rows.
pub(crate) fn np_sum_f64(a: &[f64]) -> f64 {
    pairwise_sum(a)
}

fn pairwise_sum<T>(a: &[T]) -> T
where
    T: Copy + Default + std::ops::Add<Output = T>,
{
    let n = a.len();
    if n < 8 {
        let mut res = T::default();
        for &x in a {
            res = res + x;
        }
        res
    } else if n <= 128 {
        let mut r = [T::default(); 8];
        r.copy_from_slice(&a[..8]);
        let mut i = 8;
        while i < n - n % 8 {
            for j in 0..8 {
                r[j] = r[j] + a[i + j];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &x in &a[i..] {
            res = res + x;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        pairwise_sum(&a[..n2]) + pairwise_sum(&a[n2..])
    }
}

/// `weight * np.sum(np.square(action))` with a float32 action and a Python-float weight:
/// float32 throughout under NEP 50 (the weight is rounded to float32).
pub(crate) fn control_cost(weight: f64, action: &[f32]) -> f32 {
    let squares: Vec<f32> = action.iter().map(|a| a * a).collect();
    weight as f32 * np_sum_f32(&squares)
}
