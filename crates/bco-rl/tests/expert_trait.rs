//! An expert trainer added through the traits alone (`ExpertAlgorithm` for its config,
//! `OffPolicy` for its learner; no line in the list of `bco_rl::config`) trains in the same
//! expert run directory as the built-in ones: config.toml, progress.csv with its periodic
//! evaluations, checkpoints, resume after an interruption equal to the uninterrupted run, the
//! final policy and summary.

mod common;
use common::progress;

use std::path::Path;

use bco_envs::{Action, EnvRng, Space};
use bco_nn::mlp::{Dense, argmax};
use bco_nn::{Head, Net};
use bco_rl::expert::ExpertAlgorithm;
use bco_rl::off_policy::{self, OffPolicy};
use bco_rl::run::{
    ExpertLearner, ExpertRun, ExpertSummary, Observer, Quiet, RunSettings, StepLosses,
    checkpoint_scalars,
};
use bco_rl::{Batch, Error};
use bco_run::{Reopen, Row};
use rand::Rng;
use serde::{Deserialize, Serialize};

/// A toy trainer: a linear Q-function, one least-squares step toward the one-step reward per
/// minibatch (a contextual bandit's regression, not an RL algorithm of note), acting
/// epsilon-greedily.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
struct LinearQConfig {
    learning_rate: f32,
    epsilon: f64,
}

impl ExpertAlgorithm for LinearQConfig {
    fn check_action_space(&self, env: &str, space: &Space) -> Result<(), Error> {
        match space {
            Space::Discrete { .. } => Ok(()),
            _ => Err(Error::Config(format!(
                "linear-q needs discrete actions; {env} has {space:?}"
            ))),
        }
    }
    fn validate(&self) -> Result<(), Error> {
        if self.learning_rate.is_nan() || self.learning_rate <= 0.0 {
            return Err(Error::Config(
                "linear_q: learning_rate must be positive".into(),
            ));
        }
        Ok(())
    }
    fn train(&self, run: &ExpertRun, observer: &mut dyn Observer) -> Result<ExpertSummary, Error> {
        let env = bco_envs::make(&run.config.env)?;
        let Space::Discrete { n } = *env.action_space() else {
            return Err(Error::Config("linear-q needs discrete actions".into()));
        };
        let obs_dim = env.observation_space().flat_dim();
        off_policy::train(
            run,
            env,
            1,
            10_000,
            |dir, scalars| {
                let steps: u64 = checkpoint_scalars(dir, scalars, "linear-q")?;
                let q = run.checkpoint_net(dir, "q.safetensors", obs_dim)?;
                Ok(LinearQ {
                    cfg: self.clone(),
                    q: q.layers[0].clone(),
                    steps,
                })
            },
            |_| {
                Ok(LinearQ {
                    cfg: self.clone(),
                    q: Dense {
                        in_dim: obs_dim,
                        out_dim: n,
                        w: vec![0.0; obs_dim * n],
                        b: vec![0.0; n],
                    },
                    steps: 0,
                })
            },
            observer,
        )
    }
}

struct LinearQ {
    cfg: LinearQConfig,
    q: Dense,
    steps: u64,
}

impl LinearQ {
    fn values(&self, obs: &[f32]) -> Vec<f32> {
        let (i, o) = (self.q.in_dim, self.q.out_dim);
        (0..o)
            .map(|a| self.q.b[a] + (0..i).map(|k| obs[k] * self.q.w[k * o + a]).sum::<f32>())
            .collect()
    }
}

impl ExpertLearner for LinearQ {
    fn policy(&self) -> Result<Net, Error> {
        let n = self.q.out_dim;
        Ok(Net::plain(vec![self.q.clone()], Head::Discrete { n }))
    }
    fn gradient_steps(&self) -> u64 {
        self.steps
    }
    fn save_to(&self, dir: &Path, meta: &serde_json::Value) -> Result<serde_json::Value, Error> {
        self.policy()?.save(&dir.join("q.safetensors"), meta)?;
        Ok(serde_json::json!(self.steps))
    }
}

impl OffPolicy for LinearQ {
    fn act(
        &self,
        obs: &[f32],
        _env_steps: u64,
        _total_steps: u64,
        rng: &mut EnvRng,
    ) -> Result<(Action, Vec<f32>), Error> {
        let a = if rng.random::<f64>() < self.cfg.epsilon {
            rng.random_range(0..self.q.out_dim)
        } else {
            argmax(&self.values(obs))
        };
        Ok((Action::Discrete(a), vec![a as f32]))
    }
    fn gradient_steps_due(&self, env_steps: u64) -> usize {
        usize::from(env_steps > 64)
    }
    fn batch_size(&self) -> usize {
        32
    }
    fn train_on(&mut self, batch: &Batch, _rng: &mut EnvRng) -> Result<StepLosses, Error> {
        let (i, o) = (self.q.in_dim, self.q.out_dim);
        let (mut w, mut b, mut loss) = (vec![0.0; i * o], vec![0.0; o], 0.0f64);
        for r in 0..batch.size {
            let obs = &batch.obs[r * i..(r + 1) * i];
            let a = batch.actions[r] as usize;
            let err = self.values(obs)[a] - batch.rewards[r];
            loss += f64::from(err * err);
            b[a] += err;
            for k in 0..i {
                w[k * o + a] += err * obs[k];
            }
        }
        let lr = self.cfg.learning_rate / batch.size as f32;
        self.q.w.iter_mut().zip(&w).for_each(|(p, g)| *p -= lr * g);
        self.q.b.iter_mut().zip(&b).for_each(|(p, g)| *p -= lr * g);
        self.steps += 1;
        Ok(vec![("critic_loss", loss / batch.size as f64)])
    }
}

const CONFIG: LinearQConfig = LinearQConfig {
    learning_rate: 0.05,
    epsilon: 0.2,
};

/// The toy's run directory for 1000 steps, opened as `ExpertRun::open` opens a built-in
/// trainer's.
fn open(dir: &Path) -> Result<ExpertRun, Error> {
    let settings = RunSettings {
        algo: "linear-q",
        env: "CartPole-v1".into(),
        seed: 5,
        total_steps: 1_000,
        eval_freq: 400,
        eval_episodes: 3,
        checkpoint_freq: 300,
        tensorboard: true,
        log_interval: 200,
    };
    let toml = format!(
        "algo = \"linear-q\"\nenv = \"CartPole-v1\"\n\n[linear_q]\n{}",
        toml::to_string(&CONFIG).expect("toml")
    );
    CONFIG.validate()?;
    let env = bco_envs::make("CartPole-v1")?;
    CONFIG.check_action_space("CartPole-v1", env.action_space())?;
    ExpertRun::create(dir, settings, &toml, |text| match text == toml {
        true => Ok(Reopen::Same),
        false => Err(Error::Config("another config".into())),
    })
}

/// Train the toy in `dir` on `threads` threads.
fn train(dir: &Path, threads: usize, observer: &mut dyn Observer) -> Result<ExpertSummary, Error> {
    bco_demos::threads::install(Some(threads), || CONFIG.train(&open(dir)?, observer))
}

/// Stops the run at its first row at or past `.0` environment steps.
struct StopAt(u64);

impl Observer for StopAt {
    fn committed(&mut self, row: &dyn Row) -> Result<(), Error> {
        if row.env_steps() >= self.0 {
            return Err(Error::Interrupted(row.env_steps()));
        }
        Ok(())
    }
}

#[test]
fn a_trainer_added_through_the_traits_alone_trains_checkpoints_and_resumes() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let (a, b) = (tmp.path().join("a"), tmp.path().join("b"));
    let one = train(&a, 1, &mut Quiet).expect("train a");
    assert_eq!((one.algo.as_str(), one.env_steps), ("linear-q", 1_000));
    assert_eq!(one.final_eval.episodes, 3);
    for file in [
        "config.toml",
        "policy.safetensors",
        "policy_best.safetensors",
    ] {
        assert!(a.join(file).exists(), "{file}");
    }
    let rows = progress(&a);
    assert_eq!(
        rows.len(),
        1 + 5,
        "a header and a row every 200 steps: {rows:?}"
    );

    // B is interrupted at its row of step 600 (after the checkpoint at the first episode end
    // past 300 steps), then the same command goes on from that checkpoint.
    let err = train(&b, 1, &mut StopAt(600)).expect_err("interrupted");
    assert!(matches!(err, Error::Interrupted(600)), "{err}");
    assert!(b.join("checkpoints").join("state.json").exists());
    let resumed = train(&b, 2, &mut Quiet).expect("resume b");
    assert_eq!(progress(&a), progress(&b));
    assert_eq!(one.final_eval, resumed.final_eval);
    let (pa, _) = Net::load(&a.join("policy.safetensors")).expect("policy a");
    let (pb, _) = Net::load(&b.join("policy.safetensors")).expect("policy b");
    assert_eq!(pa, pb);

    // Its config checks run before a run directory is made.
    let bad = LinearQConfig {
        learning_rate: 0.0,
        ..CONFIG
    };
    assert!(bad.validate().is_err());
    let pendulum = bco_envs::make("Pendulum-v1").expect("env");
    let e = CONFIG
        .check_action_space("Pendulum-v1", pendulum.action_space())
        .expect_err("a Box action space");
    assert!(e.to_string().contains("discrete"), "{e}");
}
