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
//! - `reset`: `mj_resetData`, then the env's `reset_model` noise from our own
//!   [`EnvRng`](crate::EnvRng) (same distributions as Gymnasium's `np_random`, not the same
//!   draws).
//!
//! The files: `sim.rs` is the model and its data (`Sim`: the list above), `locomotion.rs` the
//! env the four share ([`Locomotion`]: spaces, reset, step, state), and each env's file only
//! what is its own ([`Task`]: model, observation, reward terms, termination, defaults):
//! `half_cheetah.rs`, `ant.rs`, `planar.rs` (Hopper and Walker2d).
//!
//! Gymnasium's MuJoCo observations are float64; `step` and `reset` give them rounded to
//! float32 (what bco's learners and datasets take), and `obs_f64()` gives Gymnasium's float64
//! values exactly (`state()` the exact `qpos`/`qvel`).
//!
//! Where the files are: the library is found through the rpath that `crates/bco-build` gives
//! each linking package (`$ORIGIN/../lib` first, for an installed `bco`; the clone's
//! `third_party/mujoco/lib` last), or the dynamic loader's usual search; the model XMLs as
//! [`models_dir`] says.

mod ant;
mod half_cheetah;
mod locomotion;
mod planar;
mod sim;

pub use ant::{Ant, AntV5};
pub use half_cheetah::{HalfCheetah, HalfCheetahV5};
pub use locomotion::{Locomotion, RewardTerms, StepTerms, Task};
pub use planar::{Hopper, HopperV5, Planar, PlanarSpec, Walker2d, Walker2dV5};
pub use sim::ResetNoise;

use std::path::PathBuf;

use sim::Sim;

use crate::EnvError;

/// The directory a host program chose with [`set_models_dir`], and what to do when a model
/// is missing from it.
static CHOSEN_MODELS_DIR: std::sync::OnceLock<(PathBuf, String)> = std::sync::OnceLock::new();

/// Choose the model directory for this process, below `$BCO_MUJOCO_MODELS` and above the
/// defaults of [`models_dir`]; `remedy` says how to get a model that is missing there. The
/// Python package calls it on import with Gymnasium's own `gymnasium/envs/mujoco/assets` (the
/// same XMLs), since a Python extension has no `PREFIX/bin`. The first choice stands: a later
/// call returns `false` and changes nothing.
pub fn set_models_dir(dir: PathBuf, remedy: String) -> bool {
    CHOSEN_MODELS_DIR.set((dir, remedy)).is_ok()
}

/// The model directory: `$BCO_MUJOCO_MODELS`; else the one chosen by [`set_models_dir`]; else,
/// when it exists, `PREFIX/share/bco/mujoco/models` for a binary at `PREFIX/bin/` (where
/// `tools/install.sh` puts the XMLs, so that an installed `bco` does not need the clone); else
/// the workspace's `third_party/mujoco/models`.
pub fn models_dir() -> PathBuf {
    if let Some(dir) = std::env::var_os("BCO_MUJOCO_MODELS") {
        return PathBuf::from(dir);
    }
    if let Some((dir, _)) = CHOSEN_MODELS_DIR.get() {
        return dir.clone();
    }
    let installed = std::env::current_exe()
        .ok()
        .and_then(|exe| Some(exe.parent()?.parent()?.join("share/bco/mujoco/models")));
    match installed {
        Some(dir) if dir.is_dir() => dir,
        _ => PathBuf::from(concat!(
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
                "the MuJoCo model {} is missing: {} (or point BCO_MUJOCO_MODELS at a directory \
                 holding Gymnasium 1.4's {xml})",
                path.display(),
                match CHOSEN_MODELS_DIR.get() {
                    Some((_, remedy)) if std::env::var_os("BCO_MUJOCO_MODELS").is_none() => {
                        remedy.as_str()
                    }
                    _ => "run tools/setup_mujoco.sh",
                }
            ),
        })
    }
}

/// Each MuJoCo id here, its model XML and its frame skip (Gymnasium's `frame_skip`).
const MODELS: [(&str, &str, usize); 4] = [
    model::<HalfCheetahV5>(),
    model::<AntV5>(),
    model::<HopperV5>(),
    model::<Walker2dV5>(),
];

const fn model<T: Task>() -> (&'static str, &'static str, usize) {
    (T::ID, T::XML, T::FRAME_SKIP)
}

/// For a MuJoCo id, whether its model XML is there ([`EnvError::Unavailable`] if not); `Ok`
/// for any other id. [`crate::make`] calls it before making the env.
pub fn check_available(id: &str) -> Result<(), EnvError> {
    match MODELS.iter().find(|(i, ..)| *i == id) {
        Some((id, xml, _)) => model_path(id, xml).map(|_| ()),
        None => Ok(()),
    }
}

/// Whether `id` is one of the MuJoCo envs here.
pub fn is_mujoco(id: &str) -> bool {
    MODELS.iter().any(|(i, ..)| *i == id)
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
    let (_, xml, frame_skip) =
        MODELS
            .iter()
            .find(|(i, ..)| *i == id)
            .ok_or_else(|| EnvError::Unavailable {
                id: id.to_string(),
                why: "not a MuJoCo env".to_string(),
            })?;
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
