//! The generator and the discriminator saved at the end of each iteration, and read back to
//! resume.

use std::path::Path;

use super::AdversarialConfig;
use super::discriminator::{Discriminator, Input};
use crate::Error;
use bco_envs::Space;
use bco_nn::adam::slice_sizes;
use bco_nn::{Adam, Head, Net};
use bco_rl::ppo::{Ppo, Workers};
use bco_run::run_error;

/// The discriminator's optimizer state in an iteration's folder.
const DISC_OPTIM: &str = "discriminator_adam.safetensors";

/// The generator and the discriminator, saved at the end of each iteration into
/// `learner_dir/iter-K/` (written as `iter-K.tmp/`, then renamed: a folder is whole or absent).
pub(super) fn save_learner(
    dir: &Path,
    i: usize,
    ppo: &Ppo,
    workers: &mut Workers,
    disc: Option<&Discriminator>,
) -> Result<(), Error> {
    let tmp = dir.join(format!("iter-{i}.tmp"));
    let _ = std::fs::remove_dir_all(&tmp);
    std::fs::create_dir_all(&tmp).map_err(|e| run_error(&tmp, e))?;
    let meta = serde_json::json!({"role": "gail learner state", "iteration": i});
    let scalars = workers.snapshot(ppo.gradient_steps)?;
    let generator = ppo.save_to(&tmp, &meta, &scalars)?;
    let text =
        serde_json::to_string(&generator).map_err(|e| Error::Config(format!("gail state: {e}")))?;
    bco_demos::atomic::write_bytes(&tmp.join("generator.json"), text.as_bytes())?;
    if let Some(disc) = disc {
        let d = Net::plain(disc.layers.clone(), Head::value());
        d.save(&tmp.join("discriminator.safetensors"), &meta)?;
        disc.adam.save(&tmp.join(DISC_OPTIM))?;
    }
    let done = dir.join(format!("iter-{i}"));
    let _ = std::fs::remove_dir_all(&done);
    std::fs::rename(&tmp, &done).map_err(|e| run_error(&done, e))
}

/// What [`save_learner`] wrote for iteration `i`.
#[allow(clippy::too_many_arguments)]
pub(super) fn load_learner(
    dir: &Path,
    i: usize,
    config: &AdversarialConfig,
    input: Option<Input>,
    env: &str,
    obs_dim: usize,
    space: &Space,
    seed: u64,
) -> Result<(Ppo, Workers, Option<Discriminator>), Error> {
    let folder = dir.join(format!("iter-{i}"));
    let missing = |why: String| Error::Run {
        path: folder.clone(),
        why: format!(
            "cannot resume the gail/gaifo run ({why}); remove the run directory to start again"
        ),
    };
    let text = std::fs::read_to_string(folder.join("generator.json"))
        .map_err(|e| missing(e.to_string()))?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| missing(e.to_string()))?;
    let (ppo, scalars) = Ppo::load_from(&config.ppo, env, &folder, v, obs_dim, space)?;
    let workers = Workers::restore(env, scalars, seed)?;
    let Some(input) = input else {
        return Ok((ppo, workers, None));
    };
    let (d, _) = Net::load(&folder.join("discriminator.safetensors"))?;
    let sizes: Vec<usize> = slice_sizes(&d.layers).collect();
    let adam = Adam::load(&folder.join(DISC_OPTIM), 1e-8, &sizes)?;
    let disc = Discriminator::from_parts(input, obs_dim, space, &d.layers, Some(adam))?;
    Ok((ppo, workers, Some(disc)))
}
