//! Bad input, drawn rather than listed: configs of every learner and `bco train` flag sets,
//! mutated over the config's schema (wrong types, extremes, NaN and infinities, unknown keys,
//! another learner's section, bad env, demonstrations, seeds, threads, counts, widths), run
//! through the `bco` binary on MountainCar. For every case the command either succeeds with a
//! complete run directory that the same command resumes, or is a clear error (exit status 2, a
//! message, no panic, no signal, no hang) that wrote no run; a config accepted but long is
//! stopped once its run has started, and its config.toml must read back.
//!
//! The draws are deterministic (a fixed seed, a fixed number of cases, no failure file), so
//! CI runs the same cases each time; `PROPTEST_CASES=N` draws more locally.

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use bco::experiment::ExperimentConfig;
use proptest::prelude::*;
use proptest::sample::Index;
use proptest::test_runner::{Config, RngAlgorithm, TestCaseError, TestRng, TestRunner};

/// A case that has written no run by then hangs.
const HANG: Duration = Duration::from_secs(60);
/// How long an accepted run may go on after its config.toml is written before it is stopped:
/// the valid base runs take a fraction of a second, so one still going is a long one.
const GRACE: Duration = Duration::from_secs(2);
/// The address space each case may take: an accepted config is bounded well below it, so an
/// allocation that fails here is one bco should have refused.
const MEMORY: u64 = 8 << 30;

/// The demonstrations, the normalization cache, and the folder the cases write in.
struct Fixture {
    dir: tempfile::TempDir,
    demos: PathBuf,
    continuous: PathBuf,
    cache: PathBuf,
    /// How the cases ended: ran, refused, long (printed with `--nocapture`).
    tally: std::sync::Mutex<std::collections::BTreeMap<&'static str, usize>>,
}

impl Fixture {
    fn new() -> Self {
        let dir = tempfile::tempdir().expect("temporary folder");
        let cache = dir.path().join("cache");
        let collect = |env: &str, out: &Path| {
            let status = Command::new(env!("CARGO_BIN_EXE_bco"))
                .args(["demos", "collect", "--env", env, "--expert", "scripted"])
                .args(["--episodes", "2", "--seed", "0", "--out"])
                .arg(out)
                .env("BCO_CACHE_DIR", &cache)
                .stdout(Stdio::null())
                .status()
                .expect("bco runs");
            assert!(status.success(), "collecting {env}");
        };
        let demos = dir.path().join("demos");
        collect("MountainCar-v0", &demos);
        let continuous = dir.path().join("continuous");
        collect("MountainCarContinuous-v0", &continuous);
        std::fs::create_dir(dir.path().join("empty")).expect("empty folder");
        Self {
            dir,
            demos,
            continuous,
            cache,
            tally: Default::default(),
        }
    }

    fn count(&self, kind: &'static str, line: &str) {
        eprintln!("{kind}: {line}");
        let mut tally = self.tally.lock().unwrap_or_else(|p| p.into_inner());
        *tally.entry(kind).or_default() += 1;
    }

    /// Both ends must have been reached: cases that all run, or all fail, prove little.
    fn check_tally(&self, at_least: usize) {
        let tally = self.tally.lock().unwrap_or_else(|p| p.into_inner());
        eprintln!("cases: {tally:?}");
        for kind in ["ran", "refused"] {
            let n = tally.get(kind).copied().unwrap_or(0);
            assert!(n >= at_least, "only {n} cases {kind}: {tally:?}");
        }
    }

    /// A folder of its own for the next case.
    fn case_dir(&self, n: usize) -> PathBuf {
        let d = self.dir.path().join(format!("case{n}"));
        std::fs::create_dir(&d).expect("case folder");
        d
    }
}

/// What a run of `bco` came to.
#[derive(Debug)]
enum Ended {
    Exited {
        code: Option<i32>,
        signal: Option<i32>,
        stderr: String,
    },
    /// Still going `GRACE` after its run started: stopped.
    Long,
    Hung,
}

/// Run `bco args` with the fixture's cache and a bound on memory; stop it once the run it
/// starts in `run_dir` has gone on for `GRACE` (`None`: a run that resumes, given `HANG`),
/// or after `HANG`.
fn bco(fx: &Fixture, case: &Path, args: &[String], run_dir: Option<&Path>) -> Ended {
    let err_path = case.join("stderr.txt");
    let err = std::fs::File::create(&err_path).expect("stderr file");
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_bco"));
    cmd.args(args)
        .env("BCO_CACHE_DIR", &fx.cache)
        .env_remove("BCO_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(err);
    #[cfg(unix)]
    {
        use std::os::unix::process::CommandExt;
        // SAFETY: setrlimit is async-signal-safe and touches nothing of the parent's.
        unsafe {
            cmd.pre_exec(|| {
                let limit = libc::rlimit {
                    rlim_cur: MEMORY,
                    rlim_max: MEMORY,
                };
                if libc::setrlimit(libc::RLIMIT_AS, &limit) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                Ok(())
            });
        }
    }
    let mut child = cmd.spawn().expect("the bco binary starts");
    let start = Instant::now();
    let mut started: Option<Instant> = None;
    let config = run_dir.map(|d| d.join("config.toml"));
    loop {
        if let Some(status) = child.try_wait().expect("wait") {
            #[cfg(unix)]
            let signal = std::os::unix::process::ExitStatusExt::signal(&status);
            #[cfg(not(unix))]
            let signal = None;
            return Ended::Exited {
                code: status.code(),
                signal,
                stderr: std::fs::read_to_string(&err_path).unwrap_or_default(),
            };
        }
        if started.is_none() && config.as_ref().is_some_and(|c| c.exists()) {
            started = Some(Instant::now());
        }
        let stop = match started {
            Some(t) => (t.elapsed() > GRACE).then_some(Ended::Long),
            None => (start.elapsed() > HANG).then_some(Ended::Hung),
        };
        if let Some(ended) = stop {
            let _ = child.kill();
            let _ = child.wait();
            return ended;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The learners' base configs: each valid, each run in well under a second.
fn bases(fx: &Fixture) -> Vec<toml::Table> {
    let net = "hidden = [8]\nmax_epochs = 2\nbatch_size = 16\n";
    let head = |algo: &str, demos: &Path, env: &str| {
        format!(
            "algo = \"{algo}\"\nenv = \"{env}\"\ndemos = {:?}\nlabeled = 1\nseed = 0\n",
            demos.display().to_string()
        )
    };
    let discrete = |algo: &str| head(algo, &fx.demos, "MountainCar-v0");
    let gail = |algo: &str| {
        format!(
            "{}[{algo}]\ntotal_steps = 256\nrounds_per_iteration = 1\ndemo_batch_size = 32\n\
             disc_hidden = [8]\neval_episodes = 1\n[{algo}.ppo]\nn_steps = 128\nbatch_size = 32\n\
             n_epochs = 1\nhidden = [8]\n",
            discrete(algo)
        )
    };
    let texts = [
        format!(
            "{}[bc]\neval_episodes = 1\n[bc.policy_net]\n{net}",
            discrete("bc")
        ),
        format!(
            "{}[bco]\npre_demo_steps = 200\nmax_iterations = 1\neval_episodes = 1\n\
             [bco.policy_net]\n{net}[bco.inverse_net]\n{net}",
            discrete("bco")
        ),
        format!(
            "{}[bco_star]\nrollouts_per_iteration = 1\nmax_iterations = 1\neval_episodes = 1\n\
             [bco_star.policy_net]\n{net}[bco_star.inverse_net]\n{net}",
            discrete("bco-star")
        ),
        gail("gail"),
        gail("gaifo"),
        format!(
            "{}[ppo]\ntotal_steps = 256\nrounds_per_iteration = 1\neval_episodes = 1\n[ppo.ppo]\n\
             n_steps = 128\nbatch_size = 32\nn_epochs = 1\nhidden = [8]\n",
            discrete("ppo")
        ),
        format!(
            "{}[value_dice]\nhidden = [8]\nbatch_size = 16\nupdates_per_step = 1\n\
             total_steps = 200\nrandom_steps = 50\nstart_training_steps = 50\n\
             steps_per_iteration = 100\neval_episodes = 1\n",
            head("value-dice", &fx.continuous, "MountainCarContinuous-v0")
        ),
    ];
    texts
        .iter()
        .map(|text| {
            // Resolved, so that every key of the learner's section (defaults too) is there to
            // mutate.
            let config = ExperimentConfig::from_toml(text, Path::new("base.toml"))
                .unwrap_or_else(|e| panic!("{e}\n{text}"));
            config.validate().unwrap_or_else(|e| panic!("{e}\n{text}"));
            toml::from_str(&config.to_toml()).expect("resolved config")
        })
        .collect()
}

/// Integers at the edges: small counts, powers of two up to TOML's limit, the limits of
/// 32- and 64-bit integers, and two past what TOML holds (a parse error).
fn integer() -> impl Strategy<Value = String> {
    const EDGES: &[&str] = &[
        "0",
        "1",
        "-1",
        "2",
        "2147483647",
        "2147483648",
        "-2147483649",
        "4294967296",
        "9007199254740993",
        "9223372036854775807",
        "-9223372036854775808",
        "9223372036854775808",
        "18446744073709551615",
    ];
    prop_oneof![
        3 => prop::sample::select(EDGES).prop_map(str::to_string),
        2 => (0u32..63).prop_map(|k| (1i64 << k).to_string()),
        1 => (0i64..=1000).prop_map(|i| i.to_string()),
        1 => any::<i64>().prop_map(|i| i.to_string()),
    ]
}

fn floating() -> impl Strategy<Value = String> {
    const EDGES: &[&str] = &[
        "0.0",
        "-0.0",
        "0.5",
        "1.0",
        "1.5",
        "-1.5",
        "1e-300",
        "5e-324",
        "1e308",
        "-1e308",
        "1.7976931348623157e308",
        "1e400",
        "nan",
        "-nan",
        "inf",
        "-inf",
    ];
    prop_oneof![
        3 => prop::sample::select(EDGES).prop_map(str::to_string),
        1 => any::<f64>().prop_map(float),
    ]
}

fn string() -> impl Strategy<Value = String> {
    prop::sample::select(
        &[
            "\"\"",
            "\"x\"",
            "\"1\"",
            "\"nan\"",
            "\"cpu\"",
            "\"cuda\"",
            "\"wgpu\"",
            "\"bc\"",
            "\"random\"",
            "\"scripted\"",
            "\"demos\"",
            "\"relu\"",
            "\"tanh\"",
            "\"\\u0000\"",
        ][..],
    )
    .prop_map(str::to_string)
}

/// Arrays, as hidden widths are: empty, zero, too wide, too deep, wrong types.
fn array() -> impl Strategy<Value = String> {
    const ARRAYS: &[&str] = &[
        "[]",
        "[0]",
        "[1]",
        "[65536]",
        "[65537]",
        "[1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]",
        "[2147483648]",
        "[-1]",
        "[1.5]",
        "[\"a\"]",
        "[[1]]",
    ];
    prop_oneof![
        2 => prop::sample::select(ARRAYS).prop_map(str::to_string),
        1 => prop::collection::vec((0u32..20).prop_map(|k| 1u64 << k), 1..4)
            .prop_map(|w| format!("{w:?}")),
    ]
}

/// A value in TOML's own syntax, of any type.
fn literal() -> impl Strategy<Value = String> {
    prop_oneof![
        3 => integer(),
        2 => floating(),
        1 => string(),
        1 => array(),
        1 => prop::sample::select(&["true", "false", "{}", "{ a = 1 }", "1979-05-27T07:32:00Z"][..])
            .prop_map(str::to_string),
    ]
}

/// A value for a key: usually of the type the key holds now (so that the value, not its type,
/// is what is checked), sometimes of any.
#[derive(Clone, Debug)]
struct Value {
    same_type: bool,
    integer: String,
    floating: String,
    string: String,
    array: String,
    any: String,
}

impl Value {
    /// The literal to put in place of `old`.
    fn for_(&self, old: Option<&toml::Value>) -> &str {
        match old {
            Some(_) if !self.same_type => &self.any,
            Some(toml::Value::Integer(_)) => &self.integer,
            Some(toml::Value::Float(_)) => &self.floating,
            Some(toml::Value::String(_)) => &self.string,
            Some(toml::Value::Array(_)) => &self.array,
            _ => &self.any,
        }
    }
}

fn value() -> impl Strategy<Value = Value> {
    (
        prop::bool::weighted(0.8),
        integer(),
        floating(),
        string(),
        array(),
        literal(),
    )
        .prop_map(|(same_type, integer, floating, string, array, any)| Value {
            same_type,
            integer,
            floating,
            string,
            array,
            any,
        })
}

/// An f64 in TOML's syntax.
fn float(x: f64) -> String {
    if x.is_nan() {
        "nan".into()
    } else if x.is_infinite() {
        if x > 0.0 { "inf".into() } else { "-inf".into() }
    } else {
        format!("{x:?}")
    }
}

/// Keys that are optional in a config and not in the resolved one, with a value of their
/// type.
type OptionalKey = (&'static [&'static str], fn() -> toml::Value);

const OPTIONAL: &[OptionalKey] = &[
    (&["threads"], || toml::Value::Integer(1)),
    (&["demonstrations"], || toml::Value::Integer(1)),
    (&["env_kwargs"], || toml::Value::String("{}".into())),
    (&["normalization", "epsilon"], || toml::Value::Float(0.0)),
    (&["normalization", "noise_variance"], || {
        toml::Value::Float(0.0)
    }),
];

const SECTIONS: &[&str] = &[
    "bc",
    "bco",
    "bco_star",
    "gail",
    "gaifo",
    "value_dice",
    "ppo",
];

/// How demonstrations can be wrong.
#[derive(Clone, Copy, Debug)]
enum Demos {
    Missing,
    AFile,
    EmptyFolder,
    OtherEnv,
    Empty,
}

#[derive(Clone, Debug)]
enum Mutation {
    /// A key of the resolved config (an array's element too) set to a literal.
    Set(Index, Value),
    /// A key the resolved config leaves out, set.
    SetOptional(usize, Value),
    Remove(Index),
    /// An unknown key in the top level or a section.
    Unknown(Index, String),
    /// A section of a learner, with one key: another learner's, or the config's own.
    Section(usize, Value),
    Algo(String),
    Env(String),
    Demos(Demos),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let name = prop::sample::select(&["eval_episode", "lr", "Hidden", "seed ", "x"][..]);
    let algo = prop::sample::select(
        &[
            "bc",
            "bco",
            "bco-star",
            "bco*",
            "gail",
            "gaifo",
            "value-dice",
            "ppo",
            "BC",
            "",
            "sac",
        ][..],
    );
    let env = prop::sample::select(
        &[
            "CartPole-v1",
            "MountainCar-v0",
            "MountainCarContinuous-v0",
            "Pendulum-v1",
            "Acrobot-v1",
            "mountaincar-v0",
            "MountainCar-v0 ",
            "Nope-v0",
            "",
            "py:no_such_module:Env-v0",
        ][..],
    );
    let demos = prop::sample::select(
        &[
            Demos::Missing,
            Demos::AFile,
            Demos::EmptyFolder,
            Demos::OtherEnv,
            Demos::Empty,
        ][..],
    );
    prop_oneof![
        10 => (any::<Index>(), value()).prop_map(|(i, v)| Mutation::Set(i, v)),
        3 => (0..OPTIONAL.len(), value()).prop_map(|(i, v)| Mutation::SetOptional(i, v)),
        2 => any::<Index>().prop_map(Mutation::Remove),
        1 => (any::<Index>(), name).prop_map(|(i, n)| Mutation::Unknown(i, n.to_string())),
        2 => (0..SECTIONS.len(), value()).prop_map(|(i, v)| Mutation::Section(i, v)),
        1 => algo.prop_map(|a| Mutation::Algo(a.to_string())),
        1 => env.prop_map(|e| Mutation::Env(e.to_string())),
        1 => demos.prop_map(Mutation::Demos),
    ]
}

/// One step into a config: a table's key or an array's element.
#[derive(Clone, Debug, PartialEq)]
enum Step {
    Key(String),
    Elem(usize),
}

/// Every value's path (tables and arrays too, and their leaves).
fn paths(value: &toml::Value, prefix: &mut Vec<Step>, out: &mut Vec<Vec<Step>>) {
    match value {
        toml::Value::Table(t) => {
            for (k, v) in t {
                prefix.push(Step::Key(k.clone()));
                out.push(prefix.clone());
                paths(v, prefix, out);
                prefix.pop();
            }
        }
        toml::Value::Array(a) => {
            for (i, v) in a.iter().enumerate() {
                prefix.push(Step::Elem(i));
                out.push(prefix.clone());
                paths(v, prefix, out);
                prefix.pop();
            }
        }
        _ => {}
    }
}

/// The value at `path`'s parent, and `path`'s last step.
fn parent<'a>(
    root: &'a mut toml::Value,
    path: &'a [Step],
) -> Option<(&'a mut toml::Value, &'a Step)> {
    let (last, init) = path.split_last()?;
    let mut v = root;
    for step in init {
        v = match step {
            Step::Key(k) => v.get_mut(k.as_str())?,
            Step::Elem(i) => v.get_mut(*i)?,
        };
    }
    Some((v, last))
}

/// A config mutated: its text, with literals in place.
fn mutate(fx: &Fixture, base: &toml::Table, mutations: &[Mutation]) -> String {
    let mut root = toml::Value::Table(base.clone());
    let mut raws: Vec<String> = Vec::new();
    // A literal goes in as a placeholder string, replaced in the text: TOML's own syntax for
    // values the `toml` crate would not write (integers past i64, `1e400`, `-nan`).
    let mut raw = |text: &str| {
        raws.push(text.to_string());
        toml::Value::String(format!("@@raw{}@@", raws.len() - 1))
    };
    for m in mutations {
        let mut all = Vec::new();
        paths(&root, &mut Vec::new(), &mut all);
        match m {
            Mutation::Set(i, choice) => {
                let path = all[i.index(all.len())].clone();
                if let Some((p, step)) = parent(&mut root, &path) {
                    match (step, p) {
                        (Step::Key(k), toml::Value::Table(t)) => {
                            let value = raw(choice.for_(t.get(k)));
                            t.insert(k.clone(), value);
                        }
                        (Step::Elem(e), toml::Value::Array(a)) => {
                            a[*e] = raw(choice.for_(a.get(*e)));
                        }
                        _ => {}
                    }
                }
            }
            Mutation::SetOptional(i, choice) => {
                let (path, example) = OPTIONAL[*i];
                let value = raw(choice.for_(Some(&example())));
                let mut v = &mut root;
                for key in &path[..path.len() - 1] {
                    let toml::Value::Table(t) = v else { break };
                    v = t
                        .entry(key.to_string())
                        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                }
                if let toml::Value::Table(t) = v {
                    t.insert(path[path.len() - 1].to_string(), value);
                }
            }
            Mutation::Remove(i) => {
                let path = all[i.index(all.len())].clone();
                if let Some((p, step)) = parent(&mut root, &path) {
                    match (step, p) {
                        (Step::Key(k), toml::Value::Table(t)) => {
                            t.remove(k);
                        }
                        (Step::Elem(e), toml::Value::Array(a)) => {
                            a.remove(*e);
                        }
                        _ => {}
                    }
                }
            }
            Mutation::Unknown(i, name) => {
                let top = Vec::new();
                let tables: Vec<&Vec<Step>> = std::iter::once(&top)
                    .chain(all.iter())
                    .filter(|p| {
                        p.iter()
                            .try_fold(&root, |v, s| match s {
                                Step::Key(k) => v.get(k.as_str()),
                                Step::Elem(e) => v.get(*e),
                            })
                            .is_some_and(toml::Value::is_table)
                    })
                    .collect();
                let path = tables[i.index(tables.len())].clone();
                let value = raw("1");
                let table = path.iter().try_fold(&mut root, |v, s| match s {
                    Step::Key(k) => v.get_mut(k.as_str()),
                    Step::Elem(e) => v.get_mut(*e),
                });
                if let Some(toml::Value::Table(t)) = table {
                    t.insert(name.clone(), value);
                }
            }
            Mutation::Section(i, choice) => {
                let value = raw(choice.for_(Some(&toml::Value::Integer(1))));
                if let toml::Value::Table(t) = &mut root {
                    let section = t
                        .entry(SECTIONS[*i].to_string())
                        .or_insert_with(|| toml::Value::Table(toml::Table::new()));
                    if let toml::Value::Table(s) = section {
                        s.insert("eval_episodes".into(), value);
                    } else {
                        *section = value;
                    }
                }
            }
            Mutation::Algo(a) => {
                root["algo"] = toml::Value::String(a.clone());
            }
            Mutation::Env(e) => {
                root["env"] = toml::Value::String(e.clone());
            }
            Mutation::Demos(d) => {
                let path = match d {
                    Demos::Missing => fx.dir.path().join("no-such-demos"),
                    Demos::AFile => fx.demos.join("data/metadata.json"),
                    Demos::EmptyFolder => fx.dir.path().join("empty"),
                    Demos::OtherEnv if root["algo"].as_str() == Some("value-dice") => {
                        fx.demos.clone()
                    }
                    Demos::OtherEnv => fx.continuous.clone(),
                    Demos::Empty => PathBuf::new(),
                };
                root["demos"] = toml::Value::String(path.display().to_string());
            }
        }
    }
    let mut text = toml::to_string_pretty(&root).expect("a table writes");
    for (n, r) in raws.iter().enumerate() {
        text = text.replace(&format!("\"@@raw{n}@@\""), r);
    }
    text
}

/// What must hold of one command's end, whatever its input.
fn judge(
    fx: &Fixture,
    case: &Path,
    args: &[String],
    run_dir: &Path,
    input: &str,
) -> Result<(), TestCaseError> {
    let ended = bco(fx, case, args, Some(run_dir));
    let fail = |why: String| {
        TestCaseError::fail(format!(
            "bco {}: {why}\n--- input ---\n{input}",
            args.join(" ")
        ))
    };
    match ended {
        Ended::Hung => Err(fail(format!("hung: no run started within {HANG:?}"))),
        Ended::Long => {
            // Accepted: what the run records must read back as a config.
            let path = run_dir.join("config.toml");
            let text = std::fs::read_to_string(&path).map_err(|e| fail(e.to_string()))?;
            ExperimentConfig::from_toml(&text, &path)
                .map_err(|e| fail(format!("its config.toml does not read back: {e}\n{text}")))?;
            fx.count("long", &args.join(" "));
            Ok(())
        }
        Ended::Exited {
            code,
            signal,
            stderr,
        } => {
            if stderr.contains("panicked") {
                return Err(fail(format!("panicked:\n{stderr}")));
            }
            if let Some(s) = signal {
                return Err(fail(format!("killed by signal {s}:\n{stderr}")));
            }
            match code {
                Some(0) => {
                    let kind = complete(fx, case, args, run_dir).map_err(fail)?;
                    fx.count(kind, &args.join(" "));
                    Ok(())
                }
                Some(2) => {
                    // Notes and warnings may come first; the error is a line of its own.
                    let error = stderr.lines().find(|l| l.starts_with("error"));
                    if error.is_none_or(|l| l.trim().len() < 16) {
                        return Err(fail(format!("exit 2 without a clear error: {stderr:?}")));
                    }
                    let wrote = run_dir.join("config.toml").exists()
                        || run_dir.join("progress.csv").exists();
                    // A run whose training diverged (a coefficient its validation accepts
                    // but training cannot take: PPO's ent_coef = 1e300) stops before writing a
                    // NaN net; its last commit stays whole, so the same command again stops
                    // the same way, not at a damaged file.
                    if wrote && stderr.contains("training diverged") {
                        return match bco(fx, case, args, Some(run_dir)) {
                            Ended::Exited {
                                code: Some(2),
                                stderr: again,
                                ..
                            } if again.contains("training diverged") => {
                                fx.count("diverged", "");
                                Ok(())
                            }
                            other => Err(fail(format!(
                                "diverged, then the same command again: {other:?}"
                            ))),
                        };
                    }
                    if wrote {
                        return Err(fail(format!(
                            "refused after the run started, leaving {}: {stderr}",
                            listing(run_dir)
                        )));
                    }
                    fx.count("refused", error.unwrap_or_default());
                    Ok(())
                }
                other => Err(fail(format!("exit status {other:?}:\n{stderr}"))),
            }
        }
    }
}

fn listing(dir: &Path) -> String {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    format!("{} [{}]", dir.display(), names.join(", "))
}

/// A finished run: every file of a run directory, a config that reads back, progress rows,
/// and the same command again resumes it without training anew.
fn complete(
    fx: &Fixture,
    case: &Path,
    args: &[String],
    run_dir: &Path,
) -> Result<&'static str, String> {
    for f in [
        "config.toml",
        "progress.csv",
        "checkpoints/state.json",
        "summary.json",
        "policy.safetensors",
    ] {
        if !run_dir.join(f).is_file() {
            return Err(format!("succeeded without {f}: {}", listing(run_dir)));
        }
    }
    let path = run_dir.join("config.toml");
    let text = std::fs::read_to_string(&path).map_err(|e| e.to_string())?;
    ExperimentConfig::from_toml(&text, &path)
        .and_then(|c| c.validate())
        .map_err(|e| format!("its config.toml does not read back: {e}\n{text}"))?;
    let progress =
        std::fs::read_to_string(run_dir.join("progress.csv")).map_err(|e| e.to_string())?;
    if progress.lines().count() < 2 {
        return Err(format!("progress.csv has no rows:\n{progress}"));
    }
    let summary =
        std::fs::read_to_string(run_dir.join("summary.json")).map_err(|e| e.to_string())?;
    serde_json::from_str::<serde_json::Value>(&summary)
        .map_err(|e| format!("summary.json is not JSON: {e}"))?;
    match bco(fx, case, args, None) {
        Ended::Exited { code: Some(0), .. } => {}
        other => return Err(format!("the same command again does not resume: {other:?}")),
    }
    let again = std::fs::read_to_string(run_dir.join("progress.csv")).map_err(|e| e.to_string())?;
    if again != progress {
        return Err(format!(
            "resuming a finished run changed progress.csv:\n{progress}\n{again}"
        ));
    }
    Ok("ran")
}

/// A runner with a fixed seed and case count, no failure file, and a bounded shrink.
fn runner(cases: u32) -> TestRunner {
    let cases = std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|c| c.parse().ok())
        .unwrap_or(cases);
    let config = Config {
        cases,
        failure_persistence: None,
        max_shrink_iters: 32,
        ..Config::default()
    };
    TestRunner::new_with_rng(config, TestRng::deterministic_rng(RngAlgorithm::ChaCha))
}

/// A value for `bco run --seed` or `--threads`.
fn flag_value() -> impl Strategy<Value = String> {
    prop_oneof![
        prop::sample::select(
            &[
                "0",
                "1",
                "2",
                "-1",
                "1024",
                "1025",
                "9223372036854775807",
                "9223372036854775808",
                "18446744073709551615",
                "18446744073709551616",
                "1.5",
                "nan",
                "",
                " 1",
                "+1",
                "0x10",
                "1e3",
            ][..]
        )
        .prop_map(str::to_string),
        any::<u64>().prop_map(|n| n.to_string()),
    ]
}

#[test]
fn drawn_configs_run_or_are_refused_clearly() {
    let fx = Fixture::new();
    let bases = bases(&fx);
    let n = std::sync::atomic::AtomicUsize::new(0);
    let strategy = (
        0..bases.len(),
        prop::collection::vec(mutation(), 0..=3),
        prop::option::weighted(0.08, flag_value()),
        prop::option::weighted(0.08, flag_value()),
    );
    let result = runner(256).run(&strategy, |(base, mutations, seed, threads)| {
        let case = fx.case_dir(n.fetch_add(1, std::sync::atomic::Ordering::Relaxed));
        let text = mutate(&fx, &bases[base], &mutations);
        let config = case.join("config.toml");
        std::fs::write(&config, &text).expect("write the config");
        let run_dir = case.join("run");
        let mut args: Vec<String> = vec![
            "run".into(),
            config.display().to_string(),
            "--out".into(),
            run_dir.display().to_string(),
        ];
        if let Some(s) = seed {
            args.extend(["--seed".into(), s]);
        }
        if let Some(t) = threads {
            args.extend(["--threads".into(), t]);
        }
        judge(&fx, &case, &args, &run_dir, &text)
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    fx.check_tally(10);
}

/// `bco train`'s flags: each base's flags, some replaced by drawn values or left out, an
/// unknown one added.
#[test]
fn drawn_train_flags_run_or_are_refused_clearly() {
    let fx = Fixture::new();
    let demos = fx.demos.display().to_string();
    let continuous = fx.continuous.display().to_string();
    let base = |algo: &str, env: &str, demos: &str, budget: &[&str]| {
        let mut flags: Vec<(String, String)> = [
            ("--algo", algo),
            ("--env", env),
            ("--demos", demos),
            ("--labeled", "1"),
            ("--eval-episodes", "1"),
        ]
        .iter()
        .map(|(k, v)| (k.to_string(), v.to_string()))
        .collect();
        for pair in budget.chunks(2) {
            flags.push((pair[0].into(), pair[1].into()));
        }
        flags
    };
    let bases = [
        base("bc", "MountainCar-v0", &demos, &[]),
        base(
            "bco-star",
            "MountainCar-v0",
            &demos,
            &["--max-iterations", "0"],
        ),
        base(
            "value-dice",
            "MountainCarContinuous-v0",
            &continuous,
            &["--steps", "1"],
        ),
    ];
    const FLAGS: &[&str] = &[
        "--algo",
        "--env",
        "--demos",
        "--labeled",
        "--demonstrations",
        "--seed",
        "--expert",
        "--expert-epsilon",
        "--eval-episodes",
        "--steps",
        "--max-iterations",
        "--threads",
        "--nope",
    ];
    let value = prop_oneof![
        4 => flag_value(),
        1 => prop::sample::select(
            &[
                "bc",
                "bco",
                "gail",
                "scripted",
                "random",
                "demos",
                "CartPole-v1",
                "Nope-v0",
                "0.01",
                "1.0",
                "-0.5",
                "inf",
                "1e-320",
            ][..]
        )
        .prop_map(str::to_string),
    ];
    let edit = (0..FLAGS.len(), prop::option::weighted(0.85, value));
    let strategy = (0..bases.len(), prop::collection::vec(edit, 0..=3));
    let n = std::sync::atomic::AtomicUsize::new(0);
    let result = runner(96).run(&strategy, |(b, edits)| {
        let case = fx.case_dir(n.fetch_add(1, std::sync::atomic::Ordering::Relaxed));
        let mut flags = bases[b].clone();
        for (f, v) in &edits {
            flags.retain(|(k, _)| k != FLAGS[*f]);
            if let Some(v) = v {
                flags.push((FLAGS[*f].to_string(), v.clone()));
            }
        }
        let run_dir = case.join("run");
        let mut args: Vec<String> = vec!["train".into()];
        for (k, v) in &flags {
            args.extend([k.clone(), v.clone()]);
        }
        args.extend(["--out".into(), run_dir.display().to_string()]);
        judge(&fx, &case, &args, &run_dir, "")
    });
    if let Err(e) = result {
        panic!("{e}");
    }
    fx.check_tally(5);
}

/// What the drawn configs found, pinned: an unknown device or an expert of normalized reward
/// that cannot run was refused only after the run directory was written, and the corrected
/// command then found "a run with a different config" there.
#[test]
fn a_config_refused_for_its_device_or_expert_writes_no_run() {
    let fx = Fixture::new();
    let bases = bases(&fx);
    let bc = toml::to_string(&bases[0]).expect("a table writes");
    let device = bc.replace("device = \"cpu\"", "device = \"wgpu\"");
    assert_ne!(device, bc);
    let scripted = bc.replace("expert = \"demos\"", "expert = \"scripted2\"");
    assert_ne!(scripted, bc);
    for (n, (text, words)) in [
        (device, "[bc.policy_net] device = \"wgpu\""),
        (scripted, "normalization.expert (--expert) = \"scripted2\""),
    ]
    .into_iter()
    .enumerate()
    {
        let case = fx.case_dir(n);
        let config = case.join("config.toml");
        std::fs::write(&config, &text).expect("write the config");
        let run_dir = case.join("run");
        let args: Vec<String> = ["run", &config.display().to_string(), "--out"]
            .iter()
            .map(|s| s.to_string())
            .chain([run_dir.display().to_string()])
            .collect();
        match bco(&fx, &case, &args, Some(&run_dir)) {
            Ended::Exited {
                code: Some(2),
                stderr,
                ..
            } => assert!(stderr.contains(words), "{stderr}"),
            other => panic!("{text}: {other:?}"),
        }
        assert!(
            !run_dir.exists(),
            "a refused config wrote {}",
            listing(&run_dir)
        );
    }
    // A scripted expert where bco has none, from the flags.
    let case = fx.case_dir(2);
    let run_dir = case.join("run");
    let args: Vec<String> = [
        "train",
        "--algo",
        "bc",
        "--env",
        "CartPole-v1",
        "--demos",
        &fx.demos.display().to_string(),
        "--expert",
        "scripted",
        "--out",
        &run_dir.display().to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    match bco(&fx, &case, &args, Some(&run_dir)) {
        Ended::Exited {
            code: Some(2),
            stderr,
            ..
        } => assert!(
            stderr.contains("--expert) = \"scripted\": there is no scripted expert"),
            "{stderr}"
        ),
        other => panic!("{other:?}"),
    }
    assert!(
        !run_dir.exists(),
        "a refused config wrote {}",
        listing(&run_dir)
    );
}
