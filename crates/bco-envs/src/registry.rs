//! Gymnasium ids, their time limits, and `make`: bco's own environments, and the ones
//! registered at run time (a user's Gymnasium env in Python, through a [`EnvFactory`]).

use std::fmt;
use std::sync::RwLock;

use crate::classic::{Acrobot, CartPole, MountainCar, MountainCarContinuous, Pendulum};
use crate::{Env, EnvError, TimeLimit};

/// A registered environment: Gymnasium's `EnvSpec`, the parts we use.
#[derive(Clone, Copy, Debug)]
pub struct EnvSpec {
    /// Gymnasium's id; for an env registered at run time, the id bco knows it by (e.g.
    /// `py:my_robot:MyRobot-v0`).
    pub id: &'static str,
    /// The time limit `gym.make` applies.
    pub max_episode_steps: usize,
    /// Gymnasium's `reward_threshold`, where it registers one.
    pub reward_threshold: Option<f64>,
    /// Gymnasium's Python entry point (`module:Class`), written into dataset metadata so that
    /// Python tools (Minari) can recreate the env.
    pub gym_entry_point: &'static str,
    maker: Maker,
}

/// How a spec makes its envs.
#[derive(Clone, Copy)]
enum Maker {
    /// One of bco's own: a fresh, unwrapped instance.
    Builtin(fn() -> Box<dyn Env>),
    /// Registered at run time.
    Factory(&'static dyn EnvFactory),
}

impl fmt::Debug for Maker {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Maker::Builtin(_) => "Builtin",
            Maker::Factory(_) => "Factory",
        })
    }
}

/// What makes the envs of an id registered at run time (a Gymnasium env in Python).
pub trait EnvFactory: Send + Sync {
    /// A fresh env that applies its own time limit, as `gym.make(id)` returns it.
    fn make(&self) -> Result<Box<dyn Env>, EnvError>;

    /// The keyword arguments the envs are made with, as a JSON object (Gymnasium's
    /// `env.spec.kwargs`): what a run directory records of the env besides its id.
    fn kwargs(&self) -> String {
        "{}".into()
    }
}

/// An env to register at run time ([`register`]).
pub struct Registration {
    pub id: String,
    pub max_episode_steps: usize,
    pub reward_threshold: Option<f64>,
    pub gym_entry_point: String,
    pub factory: Box<dyn EnvFactory>,
}

impl EnvSpec {
    /// A fresh instance wrapped in its time limit, as `gym.make(id)`.
    pub fn make(&self) -> Result<Box<dyn Env>, EnvError> {
        match self.maker {
            Maker::Builtin(new_env) => Ok(Box::new(TimeLimit::new(
                self.bare(new_env)?,
                self.max_episode_steps,
            ))),
            Maker::Factory(factory) => factory.make(),
        }
    }

    /// A fresh instance without the time limit (bco's own envs only; `None` for the others,
    /// which come with theirs).
    pub fn make_unlimited(&self) -> Option<Result<Box<dyn Env>, EnvError>> {
        match self.maker {
            Maker::Builtin(new_env) => Some(self.bare(new_env)),
            Maker::Factory(_) => None,
        }
    }

    /// One of bco's own envs, its model files checked first.
    fn bare(&self, new_env: fn() -> Box<dyn Env>) -> Result<Box<dyn Env>, EnvError> {
        #[cfg(feature = "mujoco")]
        crate::mujoco::check_available(self.id)?;
        Ok(new_env())
    }

    /// One of bco's own environments (exact to Gymnasium's), not one registered at run time.
    pub fn is_builtin(&self) -> bool {
        matches!(self.maker, Maker::Builtin(_))
    }

    /// The keyword arguments its envs are made with, as JSON (`{}` for bco's own).
    pub fn kwargs(&self) -> String {
        match self.maker {
            Maker::Builtin(_) => "{}".into(),
            Maker::Factory(factory) => factory.kwargs(),
        }
    }
}

fn boxed<E: Env + 'static>(env: E) -> Box<dyn Env> {
    Box::new(env)
}

static REGISTRY: &[EnvSpec] = &[
    EnvSpec {
        id: "CartPole-v1",
        gym_entry_point: "gymnasium.envs.classic_control.cartpole:CartPoleEnv",
        max_episode_steps: 500,
        reward_threshold: Some(475.0),
        maker: Maker::Builtin(|| boxed(CartPole::new())),
    },
    EnvSpec {
        id: "MountainCar-v0",
        gym_entry_point: "gymnasium.envs.classic_control.mountain_car:MountainCarEnv",
        max_episode_steps: 200,
        reward_threshold: Some(-110.0),
        maker: Maker::Builtin(|| boxed(MountainCar::new())),
    },
    EnvSpec {
        id: "MountainCarContinuous-v0",
        gym_entry_point: "gymnasium.envs.classic_control.continuous_mountain_car:Continuous_MountainCarEnv",
        max_episode_steps: 999,
        reward_threshold: Some(90.0),
        maker: Maker::Builtin(|| boxed(MountainCarContinuous::new())),
    },
    EnvSpec {
        id: "Pendulum-v1",
        gym_entry_point: "gymnasium.envs.classic_control.pendulum:PendulumEnv",
        max_episode_steps: 200,
        reward_threshold: None,
        maker: Maker::Builtin(|| boxed(Pendulum::new())),
    },
    EnvSpec {
        id: "Acrobot-v1",
        gym_entry_point: "gymnasium.envs.classic_control.acrobot:AcrobotEnv",
        max_episode_steps: 500,
        reward_threshold: Some(-100.0),
        maker: Maker::Builtin(|| boxed(Acrobot::new())),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "HalfCheetah-v5",
        gym_entry_point: "gymnasium.envs.mujoco.half_cheetah_v5:HalfCheetahEnv",
        max_episode_steps: 1000,
        reward_threshold: Some(4800.0),
        // `make` checks first that the model is there (`mujoco::check_available`).
        maker: Maker::Builtin(|| {
            boxed(crate::mujoco::HalfCheetah::new().unwrap_or_else(|e| panic!("{e}")))
        }),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Ant-v5",
        gym_entry_point: "gymnasium.envs.mujoco.ant_v5:AntEnv",
        max_episode_steps: 1000,
        reward_threshold: Some(6000.0),
        maker: Maker::Builtin(|| {
            boxed(crate::mujoco::Ant::new().unwrap_or_else(|e| panic!("{e}")))
        }),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Hopper-v5",
        gym_entry_point: "gymnasium.envs.mujoco.hopper_v5:HopperEnv",
        max_episode_steps: 1000,
        reward_threshold: Some(3800.0),
        maker: Maker::Builtin(|| {
            boxed(crate::mujoco::Hopper::new().unwrap_or_else(|e| panic!("{e}")))
        }),
    },
    #[cfg(feature = "mujoco")]
    EnvSpec {
        id: "Walker2d-v5",
        gym_entry_point: "gymnasium.envs.mujoco.walker2d_v5:Walker2dEnv",
        max_episode_steps: 1000,
        reward_threshold: None,
        maker: Maker::Builtin(|| {
            boxed(crate::mujoco::Walker2d::new().unwrap_or_else(|e| panic!("{e}")))
        }),
    },
];

/// bco's own environments.
pub fn registry() -> &'static [EnvSpec] {
    REGISTRY
}

/// Envs registered at run time, newest last. A spec lives as long as the process, as in
/// Gymnasium's registry (registering an id again leaks the old one: a few hundred bytes).
static REGISTERED: RwLock<Vec<&'static EnvSpec>> = RwLock::new(Vec::new());

/// Makers of registrations for ids of a prefix (e.g. `py:`), for ids nobody registered in
/// this process yet: how a fresh `bco` process resumes a run on a Python env.
type Resolver = fn(&str) -> Result<Registration, EnvError>;
static RESOLVERS: RwLock<Vec<(&'static str, Resolver)>> = RwLock::new(Vec::new());

/// Register (or replace) an env bco does not ship, e.g. a Gymnasium env in Python. The id of
/// one of bco's own envs is refused.
pub fn register(registration: Registration) -> Result<&'static EnvSpec, EnvError> {
    if REGISTRY.iter().any(|s| s.id == registration.id) {
        return Err(EnvError::Unsupported {
            env: registration.id,
            what: "be registered again",
            why: "it is one of bco's own environments; register yours under another id".into(),
        });
    }
    let spec: &'static EnvSpec = Box::leak(Box::new(EnvSpec {
        id: Box::leak(registration.id.into_boxed_str()),
        max_episode_steps: registration.max_episode_steps,
        reward_threshold: registration.reward_threshold,
        gym_entry_point: Box::leak(registration.gym_entry_point.into_boxed_str()),
        maker: Maker::Factory(Box::leak(registration.factory)),
    }));
    let mut registered = REGISTERED.write().unwrap_or_else(|e| e.into_inner());
    registered.retain(|s| s.id != spec.id);
    registered.push(spec);
    Ok(spec)
}

/// Resolve ids starting with `prefix` that are not registered with `resolve` (which
/// [`register`]s what it returns).
pub fn set_resolver(prefix: &'static str, resolve: Resolver) {
    let mut resolvers = RESOLVERS.write().unwrap_or_else(|e| e.into_inner());
    resolvers.retain(|(p, _)| *p != prefix);
    resolvers.push((prefix, resolve));
}

/// The spec of `id`, or an error that lists the known ids.
pub fn spec(id: &str) -> Result<&'static EnvSpec, EnvError> {
    if let Some(spec) = REGISTRY.iter().find(|s| s.id == id) {
        return Ok(spec);
    }
    let registered = REGISTERED.read().unwrap_or_else(|e| e.into_inner());
    if let Some(spec) = registered.iter().rev().find(|s| s.id == id) {
        return Ok(spec);
    }
    drop(registered);
    let resolver = RESOLVERS
        .read()
        .unwrap_or_else(|e| e.into_inner())
        .iter()
        .find(|(prefix, _)| id.starts_with(prefix))
        .map(|(_, resolve)| *resolve);
    if let Some(resolve) = resolver {
        return register(resolve(id)?);
    }
    if id.starts_with(PYTHON_PREFIX) {
        return Err(EnvError::Unavailable {
            id: id.to_string(),
            why: "a Gymnasium env in Python needs a bco built with Python support (`cargo \
                  build --release -p bco-cli --features python`), or the Python package \
                  (`import bco`)"
                .into(),
        });
    }
    Err(EnvError::UnknownEnv {
        id: id.to_string(),
        known: REGISTRY.iter().map(|s| s.id.to_string()).collect(),
    })
}

/// How an id names a Gymnasium env in Python: `py:ID` or `py:MODULE:ID`.
pub const PYTHON_PREFIX: &str = "py:";

/// The Gymnasium id an id names, without bco's `py:` and the module to import:
/// `py:my_robot:MyRobot-v0`, `py:MyRobot-v0` and `my_robot:MyRobot-v0` (a Minari dataset's
/// `env_spec` id) all name `MyRobot-v0`.
pub fn gymnasium_name(id: &str) -> &str {
    let id = id.strip_prefix(PYTHON_PREFIX).unwrap_or(id);
    id.rsplit(':').next().unwrap_or(id)
}

/// Make `id` as `gym.make(id)` does: the env inside its time limit.
pub fn make(id: &str) -> Result<Box<dyn Env>, EnvError> {
    spec(id)?.make()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A factory of MountainCar envs under another name, counting what it makes.
    struct Counting(std::sync::atomic::AtomicUsize);

    impl EnvFactory for Counting {
        fn make(&self) -> Result<Box<dyn Env>, EnvError> {
            self.0.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            Ok(Box::new(TimeLimit::new(MountainCar::new(), 7)))
        }
        fn kwargs(&self) -> String {
            r#"{"gravity": 1}"#.into()
        }
    }

    fn registration(id: &str) -> Registration {
        Registration {
            id: id.into(),
            max_episode_steps: 7,
            reward_threshold: None,
            gym_entry_point: "mine:Car".into(),
            factory: Box::new(Counting(0.into())),
        }
    }

    #[test]
    fn a_registered_env_is_made_by_its_factory_and_replaced_by_a_new_registration() {
        register(registration("py:mine:Car-v0")).unwrap();
        let spec = spec("py:mine:Car-v0").unwrap();
        assert!(!spec.is_builtin());
        assert_eq!(spec.kwargs(), r#"{"gravity": 1}"#);
        assert!(spec.make_unlimited().is_none());
        let mut env = make("py:mine:Car-v0").unwrap();
        assert_eq!(env.max_episode_steps(), Some(7));
        env.reset(Some(0)).unwrap();
        let mut again = registration("py:mine:Car-v0");
        again.max_episode_steps = 9;
        register(again).unwrap();
        assert_eq!(spec_of("py:mine:Car-v0").max_episode_steps, 9);
        assert!(spec_of("MountainCar-v0").is_builtin());
    }

    fn spec_of(id: &str) -> &'static EnvSpec {
        spec(id).unwrap()
    }

    #[test]
    fn bcos_own_ids_cannot_be_registered_over() {
        let err = register(registration("CartPole-v1")).unwrap_err();
        assert!(err.to_string().contains("one of bco's own"), "{err}");
        assert!(spec("CartPole-v1").unwrap().is_builtin());
    }

    #[test]
    fn a_resolver_registers_ids_of_its_prefix_on_first_use() {
        set_resolver("test-resolver:", |id| Ok(registration(id)));
        let resolved = spec_of("test-resolver:Car-v3");
        assert_eq!(resolved.id, "test-resolver:Car-v3");
        assert!(
            std::ptr::eq(resolved, spec_of("test-resolver:Car-v3")),
            "registered once"
        );
        // Without a resolver, a `py:` id says what is missing; another id lists bco's.
        let err = spec("py:nobody:Registered-v0").err().map(|e| e.to_string());
        let err = err.unwrap_or_default();
        if !RESOLVERS
            .read()
            .unwrap()
            .iter()
            .any(|(p, _)| *p == PYTHON_PREFIX)
        {
            assert!(err.contains("--features python"), "{err}");
        }
        let err = spec("Nope-v0").unwrap_err().to_string();
        assert!(
            err.contains("py:MODULE:ID") && err.contains("CartPole-v1"),
            "{err}"
        );
    }

    #[test]
    fn gymnasium_names_drop_bcos_prefix_and_the_module() {
        assert_eq!(gymnasium_name("py:my_robot:MyRobot-v0"), "MyRobot-v0");
        assert_eq!(gymnasium_name("my_robot.envs:MyRobot-v0"), "MyRobot-v0");
        assert_eq!(gymnasium_name("py:MyRobot-v0"), "MyRobot-v0");
        assert_eq!(gymnasium_name("CartPole-v1"), "CartPole-v1");
    }
}
