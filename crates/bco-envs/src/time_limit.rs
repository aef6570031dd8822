//! The wrapper `gym.make` puts around an env: `TimeLimit` plus `OrderEnforcing`.

use crate::{Action, Env, EnvError, Info, PhysicalState, Space, Step};

/// Sets `truncated` once `max_episode_steps` steps have passed since the last reset (or
/// `set_state`), and refuses `step` before the first reset, as Gymnasium's `TimeLimit` and
/// `OrderEnforcing` wrappers do.
pub struct TimeLimit<E> {
    env: E,
    max_episode_steps: usize,
    /// Steps since the last reset; `None` before the first reset.
    elapsed: Option<usize>,
}

impl<E: Env> TimeLimit<E> {
    pub fn new(env: E, max_episode_steps: usize) -> Self {
        Self {
            env,
            max_episode_steps,
            elapsed: None,
        }
    }

    /// The wrapped env.
    pub fn inner(&self) -> &E {
        &self.env
    }

    /// Steps taken since the last reset, if the env was reset.
    pub fn elapsed_steps(&self) -> Option<usize> {
        self.elapsed
    }
}

impl<E: Env> Env for TimeLimit<E> {
    fn id(&self) -> &str {
        self.env.id()
    }
    fn observation_space(&self) -> &Space {
        self.env.observation_space()
    }
    fn action_space(&self) -> &Space {
        self.env.action_space()
    }
    fn reset(&mut self, seed: Option<u64>) -> Result<Vec<f32>, EnvError> {
        let obs = self.env.reset(seed)?;
        self.elapsed = Some(0);
        Ok(obs)
    }
    fn step(&mut self, action: &Action) -> Result<Step, EnvError> {
        let Some(elapsed) = self.elapsed else {
            return Err(EnvError::ResetNeeded {
                env: self.env.id().to_string(),
            });
        };
        let mut step = self.env.step(action)?;
        let elapsed = elapsed + 1;
        self.elapsed = Some(elapsed);
        if elapsed >= self.max_episode_steps {
            step.truncated = true;
        }
        Ok(step)
    }
    fn state(&self) -> Result<PhysicalState, EnvError> {
        self.env.state()
    }
    fn set_state(&mut self, state: &PhysicalState) -> Result<Vec<f32>, EnvError> {
        let obs = self.env.set_state(state)?;
        self.elapsed = Some(0);
        Ok(obs)
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(self.max_episode_steps)
    }
    fn obs_f64(&self) -> Option<Vec<f64>> {
        self.env.obs_f64()
    }
    fn info(&self) -> Info {
        self.env.info()
    }
}
