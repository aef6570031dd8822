//! A policy by name, as every entry point takes one (`--expert`, `--policy`, a sweep input,
//! `bco.collect`): `random`, `scripted` or a policy file (a `.safetensors` network: `bco
//! train`'s or `bco expert train`'s `RUN/policy.safetensors`),
//! optionally made an epsilon-expert.

use std::path::Path;

use bco_demos::Policy;
use bco_demos::policy::{self, ActionNoise, EpsilonExpert};
use bco_envs::Space;
use bco_nn::{Net, NetPolicy};

use crate::Error;
use bco_run::run_error;

/// The policy `name` names on `env_id` (whose actions are `action_space`), with `noise` an
/// epsilon-expert; and its description (`scripted epsilon-expert (epsilon 0.01)`).
pub fn resolve(
    name: &str,
    env_id: &str,
    action_space: &Space,
    noise: Option<ActionNoise>,
) -> Result<(Box<dyn Policy>, String), Error> {
    if name == "random" || name == "scripted" {
        let p = policy::by_name(name, env_id, action_space, noise)?;
        return Ok((p, policy::describe(name, noise)));
    }
    let base: Box<dyn Policy> = Box::new(NetPolicy::new(load_policy_file(name, env_id)?));
    let p: Box<dyn Policy> = match noise {
        None => base,
        Some(n) => Box::new(
            EpsilonExpert::new(base, n, action_space.clone()).map_err(policy::PolicyError::from)?,
        ),
    };
    Ok((p, policy::describe(name, noise)))
}

/// A policy network file, after checking that it is a policy trained on `env_id` whose inputs
/// are that env's observations.
pub fn load_policy_file(name: &str, env_id: &str) -> Result<Net, Error> {
    let path = Path::new(name);
    let refuse = |why: String| run_error(path, why);
    if !path.exists() {
        return Err(Error::Config(format!(
            "`{name}` is neither `random`, `scripted` nor an existing policy file (.safetensors)"
        )));
    }
    let (net, meta) = Net::load(path)?;
    let trained_on = meta.get("env_id").and_then(|v| v.as_str()).unwrap_or("");
    if trained_on != env_id {
        return Err(refuse(format!(
            "trained on `{trained_on}`, not {env_id}; use it with --env {trained_on}"
        )));
    }
    if meta.get("role").and_then(|v| v.as_str()) == Some("inverse_model") {
        return Err(refuse(
            "an inverse dynamics model, not a policy; use the run's policy.safetensors".into(),
        ));
    }
    let obs_dim = bco_envs::make(env_id)?.observation_space().flat_dim();
    if net.in_dim() != obs_dim {
        return Err(refuse(format!(
            "takes inputs of size {}, but {env_id} observations have {obs_dim}",
            net.in_dim()
        )));
    }
    Ok(net)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn expert() -> String {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
        let path = root.join("experts/pendulum-v1-sac/policy.safetensors");
        path.to_string_lossy().into_owned()
    }

    #[test]
    fn a_policy_file_acts_on_its_own_env_only() {
        let space_of = |env: &str| bco_envs::make(env).unwrap().action_space().clone();
        let space = space_of("Pendulum-v1");
        let (_, described) = resolve(&expert(), "Pendulum-v1", &space, None).unwrap();
        assert!(described.ends_with("policy.safetensors"), "{described}");
        let noise = Some(ActionNoise::Gaussian { variance: 0.04 });
        let (_, described) = resolve(&expert(), "Pendulum-v1", &space, noise).unwrap();
        assert!(described.contains("epsilon-expert (Gaussian noise, variance 0.04)"));

        let e = load_policy_file(&expert(), "MountainCarContinuous-v0").unwrap_err();
        let e = e.to_string();
        assert!(
            e.contains("trained on `Pendulum-v1`, not MountainCarContinuous-v0"),
            "{e}"
        );
        assert!(e.contains("--env Pendulum-v1"), "{e}");
        let e = load_policy_file("no/such.safetensors", "Pendulum-v1").unwrap_err();
        assert!(
            e.to_string().contains("neither `random`, `scripted` nor"),
            "{e}"
        );
        let Err(e) = resolve("scripted", "CartPole-v1", &space_of("CartPole-v1"), None) else {
            panic!("a scripted CartPole expert")
        };
        assert!(e.to_string().contains("CartPole-v1"), "{e}");
    }

    #[test]
    fn an_inverse_dynamics_model_is_no_policy() {
        let dir = tempfile::tempdir().unwrap();
        let (net, _) = Net::load(Path::new(&expert())).unwrap();
        let path = dir.path().join("inverse_model.safetensors");
        let meta = serde_json::json!({"env_id": "Pendulum-v1", "role": "inverse_model"});
        net.save(&path, &meta).unwrap();
        let e = load_policy_file(&path.to_string_lossy(), "Pendulum-v1").unwrap_err();
        assert!(
            e.to_string()
                .contains("an inverse dynamics model, not a policy"),
            "{e}"
        );
    }
}
