//! `progress.csv`'s rows: the losses of each row's gradient steps, the loop's counters that
//! make a row ([`bco_run::progress`] writes the file, appended to and cut back on a resume).

use std::collections::VecDeque;

use bco_envs::{EnvRng, seeded_rng};
use serde::{Deserialize, Serialize};

use bco_run::Metrics;

/// What one gradient step (or PPO iteration) reports, by name: `critic_loss` (SAC's critics,
/// DQN's Q-network, PPO's value function), `actor_loss`, SAC's `ent_coef` and
/// `ent_coef_loss`. A row of `progress.csv` has their means over its steps.
pub type StepLosses = Vec<(&'static str, f64)>;

/// Losses summed over the gradient steps since the last row, by name.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Window {
    steps: u64,
    sums: Metrics,
}

impl Window {
    pub fn add(&mut self, losses: &[(&'static str, f64)]) {
        self.steps += 1;
        for &(name, value) in losses {
            // From -0.0, the identity of `+`: a first value is kept to the bit.
            *self.sums.entry(name.into()).or_insert(-0.0) += value;
        }
    }
}

/// One row of `progress.csv`: the loop's counters and evaluations, then the trainer's metrics
/// (its losses' means over the row's gradient steps, none before learning starts; DQN's
/// `exploration_rate`). Evaluation columns are filled every `eval_freq` steps.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ProgressRow {
    pub env_steps: u64,
    pub episodes: u64,
    pub gradient_steps: u64,
    /// Mean return and length of the last 100 training episodes (SB3's `ep_rew_mean`).
    pub ep_return_mean: Option<f64>,
    pub ep_length_mean: Option<f64>,
    /// Deterministic evaluation: mean and (population) std of `eval_episodes` returns.
    pub eval_return_mean: Option<f64>,
    pub eval_return_std: Option<f64>,
    /// Environment steps per second over this row's interval (learning included).
    pub steps_per_second: f64,
    /// Wall time of the run so far, resumptions added up.
    pub seconds: f64,
    /// The trainer's own measurements, by name: `progress.csv`'s columns after these.
    #[serde(default, skip_serializing_if = "Metrics::is_empty")]
    pub metrics: Metrics,
}

/// TensorBoard's curves of a row, in Stable-Baselines3's tags where it has them, at the run's
/// env steps (SB3's `num_timesteps`): `rollout/` the training episodes (and DQN's exploration
/// rate), `eval/` the deterministic evaluation, `time/` the counters, `train/` the learner's
/// losses and coefficients by their own names (SAC's `actor_loss`, `critic_loss`, `ent_coef`).
impl bco_run::tensorboard::ToScalars for ProgressRow {
    fn scalars(&self) -> bco_run::tensorboard::Scalars {
        let mut s = bco_run::tensorboard::Scalars::at(self.env_steps);
        s.add("rollout/ep_rew_mean", self.ep_return_mean)
            .add("rollout/ep_len_mean", self.ep_length_mean)
            .add("eval/mean_reward", self.eval_return_mean)
            .add("eval/std_reward", self.eval_return_std)
            .add("time/fps", self.steps_per_second)
            .add("time/episodes", self.episodes as f64)
            .add("time/time_elapsed", self.seconds)
            .add("train/n_updates", self.gradient_steps as f64);
        for (name, value) in &self.metrics {
            let tag = match name.as_str() {
                "exploration_rate" => "rollout/exploration_rate".to_string(),
                other => format!("train/{other}"),
            };
            s.add(&tag, *value);
        }
        s
    }
}

impl bco_run::progress::Record for ProgressRow {
    fn metrics(&self) -> &Metrics {
        &self.metrics
    }
    fn metrics_mut(&mut self) -> &mut Metrics {
        &mut self.metrics
    }
}

/// The training loop's counters, saved with each checkpoint.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct LoopState {
    pub env_steps: u64,
    pub episodes: u64,
    pub next_checkpoint: u64,
    pub seconds: f64,
    pub best_eval: Option<f64>,
    pub window: Window,
    recent: VecDeque<(f64, usize)>,
    /// The loop generator: its seed and position (in 32-bit words, as a decimal string).
    rng_seed: u64,
    rng_word_pos: String,
}

const RECENT: usize = 100;

impl LoopState {
    pub fn new(seed: u64, checkpoint_freq: u64) -> Self {
        Self {
            env_steps: 0,
            episodes: 0,
            next_checkpoint: checkpoint_freq,
            seconds: 0.0,
            best_eval: None,
            window: Window::default(),
            recent: VecDeque::new(),
            rng_seed: seed ^ 0x5AC0_5AC0_5AC0_5AC0,
            rng_word_pos: "0".into(),
        }
    }

    /// The loop generator, where it was when this state was saved.
    pub fn rng(&self) -> EnvRng {
        let mut rng = seeded_rng(self.rng_seed);
        rng.set_word_pos(self.rng_word_pos.parse().unwrap_or(0));
        rng
    }

    pub fn set_rng(&mut self, rng: &EnvRng) {
        self.rng_word_pos = rng.get_word_pos().to_string();
    }

    pub fn finish_episode(&mut self, ret: f64, len: usize) {
        self.episodes += 1;
        if self.recent.len() == RECENT {
            self.recent.pop_front();
        }
        self.recent.push_back((ret, len));
    }

    /// The row for now; empties the loss window.
    pub fn row(
        &mut self,
        gradient_steps: u64,
        exploration_rate: Option<f64>,
        eval: Option<(f64, f64)>,
        seconds: f64,
        steps_per_second: f64,
    ) -> ProgressRow {
        let w = std::mem::take(&mut self.window);
        let mut metrics: Metrics = w
            .sums
            .into_iter()
            .map(|(name, sum)| (name, sum / w.steps as f64))
            .collect();
        if let Some(rate) = exploration_rate {
            metrics.insert("exploration_rate".into(), rate);
        }
        let n = self.recent.len();
        let mean = |f: fn(&(f64, usize)) -> f64| {
            (n > 0).then(|| self.recent.iter().map(f).sum::<f64>() / n as f64)
        };
        ProgressRow {
            env_steps: self.env_steps,
            episodes: self.episodes,
            gradient_steps,
            ep_return_mean: mean(|r| r.0),
            ep_length_mean: mean(|r| r.1 as f64),
            eval_return_mean: eval.map(|e| e.0),
            eval_return_std: eval.map(|e| e.1),
            steps_per_second,
            seconds,
            metrics,
        }
    }
}

impl bco_run::Row for ProgressRow {
    fn env_steps(&self) -> u64 {
        self.env_steps
    }
    fn describe(&self) -> String {
        let ret = self
            .ep_return_mean
            .map_or("-".into(), |r| format!("{r:.1}"));
        let eval = self
            .eval_return_mean
            .map_or(String::new(), |e| format!(", eval {e:.1}"));
        format!("step {}: return {ret} (last 100){eval}", self.env_steps)
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A window reads back as saved, and a row has its means by name.
    #[test]
    fn a_window_reads_back_and_makes_a_row_of_means() {
        let mut window = Window::default();
        window.add(&[("critic_loss", 1.0), ("actor_loss", -0.25)]);
        window.add(&[("critic_loss", 2.0), ("actor_loss", -0.75)]);
        let json = serde_json::to_string(&window).expect("json");
        assert_eq!(
            serde_json::from_str::<Window>(&json).expect("window"),
            window
        );

        let mut state = LoopState::new(0, 1);
        state.window = window;
        let row = state.row(2, Some(0.5), None, 1.0, 2.0);
        let names: Vec<&str> = row.metrics.keys().map(String::as_str).collect();
        assert_eq!(names, ["actor_loss", "critic_loss", "exploration_rate"]);
        assert_eq!(row.metrics["critic_loss"], 1.5);
        assert_eq!(row.metrics["actor_loss"], -0.5);
    }
}
