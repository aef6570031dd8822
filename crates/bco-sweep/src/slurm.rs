//! Slurm: the sweep as one job array (a task per run, `bco sweep task FILE --index I`), the
//! inputs as a job the array depends on (`--dependency=afterok`), the job ids recorded in the
//! sweep folder (`jobs.json`), and the tasks' states read back from `squeue` (and `sacct`,
//! where accounting is on).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::Command;

use serde::{Deserialize, Serialize};

use crate::local::input_exists;
use crate::status::{self, Local, State};
use crate::{Plan, SweepError};

/// `bco sweep submit`'s choices.
#[derive(Clone, Debug)]
pub struct SubmitOptions {
    pub partition: Option<String>,
    /// `--time` (`HH:MM:SS`, `D-HH:MM:SS`, minutes).
    pub time: Option<String>,
    /// CPUs per task (each run's `--threads`).
    pub cpus: usize,
    /// At most this many tasks at once (`--array=...%K`).
    pub throttle: Option<usize>,
    /// Only the runs whose task failed (cancelled, timed out, killed, errored).
    pub failed_only: bool,
    /// The `bco` binary the tasks run (this one, by absolute path).
    pub bco: PathBuf,
    /// Print the scripts, submit nothing.
    pub dry_run: bool,
}

/// One `bco sweep submit`: its job ids and the runs it holds.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Submission {
    /// The array job's id.
    pub array: String,
    /// The inputs job's id, if one was needed.
    pub inputs: Option<String>,
    /// The runs (array task ids are their plan indices).
    pub indices: Vec<usize>,
    /// Seconds since the Unix epoch.
    pub submitted: u64,
}

fn jobs_file(plan: &Plan) -> PathBuf {
    plan.sweep_dir().join("jobs.json")
}

/// The submissions recorded in the sweep folder, oldest first.
pub fn submissions(plan: &Plan) -> Result<Vec<Submission>, SweepError> {
    let path = jobs_file(plan);
    match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text).map_err(|e| {
            SweepError::io(
                &path,
                format!("cannot read the recorded job ids ({e}); remove the file to forget them"),
            )
        }),
        Err(_) => Ok(Vec::new()),
    }
}

fn record(plan: &Plan, submission: Submission) -> Result<(), SweepError> {
    let mut all = submissions(plan)?;
    all.push(submission);
    let text =
        serde_json::to_string_pretty(&all).map_err(|e| SweepError::io(&jobs_file(plan), e))?;
    bco_demos::atomic::write_bytes(&jobs_file(plan), text.as_bytes())?;
    Ok(())
}

/// `0-3,5,7-9`: indices as Slurm's `--array` takes them.
pub fn array_spec(indices: &[usize]) -> String {
    let mut sorted = indices.to_vec();
    sorted.sort_unstable();
    sorted.dedup();
    let mut parts = Vec::new();
    let mut i = 0;
    while i < sorted.len() {
        let start = sorted[i];
        let mut end = start;
        while i + 1 < sorted.len() && sorted[i + 1] == end + 1 {
            i += 1;
            end = sorted[i];
        }
        parts.push(if start == end {
            start.to_string()
        } else {
            format!("{start}-{end}")
        });
        i += 1;
    }
    parts.join(",")
}

/// Quote for bash: `'...'` with `'` as `'\''`.
fn quote(text: &str) -> String {
    format!("'{}'", text.replace('\'', r"'\''"))
}

fn absolute(path: &Path) -> Result<PathBuf, SweepError> {
    std::path::absolute(path).map_err(|e| SweepError::io(path, e))
}

/// The common `#SBATCH` lines and the command of a script.
fn script(
    plan: &Plan,
    options: &SubmitOptions,
    name: &str,
    header: &[String],
    what: &str,
    command: &str,
) -> Result<String, SweepError> {
    let cwd = std::env::current_dir().map_err(|e| SweepError::io(Path::new("."), e))?;
    let mut s = String::from("#!/bin/bash\n");
    s.push_str(&format!("#SBATCH --job-name={name}\n"));
    for h in header {
        s.push_str(&format!("#SBATCH {h}\n"));
    }
    if let Some(p) = &options.partition {
        s.push_str(&format!("#SBATCH --partition={p}\n"));
    }
    if let Some(t) = &options.time {
        s.push_str(&format!("#SBATCH --time={t}\n"));
    }
    s.push_str(&format!("#SBATCH --cpus-per-task={}\n", options.cpus));
    s.push_str(&format!("#SBATCH --chdir={}\n", cwd.display()));
    s.push_str(&format!(
        "# Written by `bco sweep submit {}`: {what}.\n",
        plan.file.display()
    ));
    s.push_str("set -euo pipefail\n");
    s.push_str(command);
    s.push('\n');
    Ok(s)
}

fn sbatch(script: &Path, extra: &[String]) -> Result<String, SweepError> {
    let output = Command::new("sbatch")
        .arg("--parsable")
        .args(extra)
        .arg(script)
        .output()
        .map_err(|e| {
            SweepError::Slurm(format!(
                "cannot run sbatch ({e}): submit from a Slurm login node, or run the sweep here \
                 with `bco sweep run`"
            ))
        })?;
    if !output.status.success() {
        return Err(SweepError::Slurm(format!(
            "sbatch {} failed: {}",
            script.display(),
            String::from_utf8_lossy(&output.stderr).trim()
        )));
    }
    // `--parsable`: `ID` or `ID;CLUSTER`.
    let text = String::from_utf8_lossy(&output.stdout);
    let id = text
        .trim()
        .split(';')
        .next()
        .unwrap_or("")
        .trim()
        .to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        return Err(SweepError::Slurm(format!(
            "sbatch {} answered {:?}, not a job id",
            script.display(),
            text.trim()
        )));
    }
    Ok(id)
}

/// What `submit` did: the scripts written and, unless a dry run, the submission recorded.
pub struct Submitted {
    pub array_script: PathBuf,
    pub inputs_script: Option<PathBuf>,
    pub submission: Option<Submission>,
    pub indices: Vec<usize>,
}

/// Write the scripts into the sweep folder and submit them: the missing inputs as one job,
/// then the runs not done and not queued (or only the failed ones) as one array that depends
/// on it.
pub fn submit(plan: &Plan, options: &SubmitOptions) -> Result<Submitted, SweepError> {
    if options.cpus == 0 {
        return Err(SweepError::Slurm("--cpus must be at least 1".into()));
    }
    if options.throttle == Some(0) {
        return Err(SweepError::Slurm("--throttle must be at least 1".into()));
    }
    let queue = if options.dry_run {
        queue_states(plan).unwrap_or_default()
    } else {
        queue_states(plan)?
    };
    let mut indices = Vec::new();
    for run in &plan.runs {
        let local = status::local(run);
        if let Local::Conflict(why) = &local {
            return Err(SweepError::Slurm(format!(
                "run {} ({}): {why}",
                run.index, run.name
            )));
        }
        if local == Local::Done {
            continue;
        }
        let queued = matches!(queue.get(&run.index), Some(State::Running | State::Pending));
        if queued {
            continue;
        }
        let failed = matches!(queue.get(&run.index), Some(State::Failed(_)))
            || status::last_line(&status::error_file(plan, run)).is_some();
        if options.failed_only && !failed {
            continue;
        }
        indices.push(run.index);
    }
    if indices.is_empty() {
        return Err(SweepError::Slurm(if options.failed_only {
            "no failed runs to resubmit (`bco sweep status` shows each run's state)".into()
        } else {
            "nothing to submit: every run is done or already queued (`bco sweep status`)".into()
        }));
    }
    let dir = plan.sweep_dir();
    let logs = dir.join("logs");
    std::fs::create_dir_all(&logs).map_err(|e| SweepError::io(&logs, e))?;
    let logs = absolute(&logs)?;
    let file = absolute(&plan.file)?;
    let bco = quote(&options.bco.display().to_string());
    let stem = plan
        .file
        .file_stem()
        .map_or("sweep".into(), |s| s.to_string_lossy().into_owned());
    let threads = options.cpus;

    let missing: Vec<_> = plan.inputs.iter().filter(|i| !input_exists(i)).collect();
    let inputs_script = if missing.is_empty() {
        None
    } else {
        let path = dir.join("inputs.sbatch");
        let text = script(
            plan,
            options,
            &format!("{stem}-inputs"),
            &[format!("--output={}/inputs-%j.out", logs.display())],
            "the sweep's inputs, made once; the runs' array depends on this job",
            &format!(
                "exec {bco} --threads {threads} sweep task {} --inputs",
                quote(&file.display().to_string())
            ),
        )?;
        bco_demos::atomic::write_bytes(&path, text.as_bytes())?;
        Some(path)
    };
    let mut array = array_spec(&indices);
    if let Some(k) = options.throttle {
        array.push_str(&format!("%{k}"));
    }
    let array_script = dir.join("array.sbatch");
    let text = script(
        plan,
        options,
        &stem,
        &[
            format!("--array={array}"),
            format!("--output={}/%A_%a.out", logs.display()),
        ],
        "one array task per run, the task id its index in `bco sweep plan`",
        &format!(
            "exec {bco} --threads {threads} sweep task {} --index \"$SLURM_ARRAY_TASK_ID\"",
            quote(&file.display().to_string())
        ),
    )?;
    bco_demos::atomic::write_bytes(&array_script, text.as_bytes())?;
    if options.dry_run {
        return Ok(Submitted {
            array_script,
            inputs_script,
            submission: None,
            indices,
        });
    }
    let inputs = match &inputs_script {
        Some(path) => Some(sbatch(path, &[])?),
        None => None,
    };
    let extra = match &inputs {
        Some(id) => vec![
            format!("--dependency=afterok:{id}"),
            "--kill-on-invalid-dep=yes".into(),
        ],
        None => Vec::new(),
    };
    let array_id = sbatch(&array_script, &extra)?;
    let submission = Submission {
        array: array_id,
        inputs,
        indices: indices.clone(),
        submitted: std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_secs()),
    };
    record(plan, submission.clone())?;
    Ok(Submitted {
        array_script,
        inputs_script,
        submission: Some(submission),
        indices,
    })
}

/// The Slurm state of every run the recorded submissions hold, by index (its latest
/// submission's task): running, pending, or, once out of the queue, failed with its log's
/// last line (a run that finished is `done` by its run directory, which the caller checks
/// first). Empty when nothing was submitted.
pub fn queue_states(plan: &Plan) -> Result<BTreeMap<usize, State>, SweepError> {
    let subs = submissions(plan)?;
    let mut states = BTreeMap::new();
    if subs.is_empty() {
        return Ok(states);
    }
    let output = Command::new("squeue")
        .args(["-h", "-r", "-o", "%i|%T"])
        .output()
        .map_err(|e| {
            SweepError::Slurm(format!(
                "this sweep has jobs recorded ({}) but squeue cannot run ({e}): ask from a Slurm \
                 login node",
                jobs_file(plan).display()
            ))
        })?;
    if !output.status.success() {
        return Err(SweepError::Slurm(format!(
            "squeue failed: {}",
            String::from_utf8_lossy(&output.stderr).trim()
        )));
    }
    let mut queue: BTreeMap<String, String> = BTreeMap::new();
    for line in String::from_utf8_lossy(&output.stdout).lines() {
        if let Some((id, state)) = line.trim().split_once('|') {
            queue.insert(id.to_string(), state.to_string());
        }
    }
    let accounting = sacct_states(&subs);
    for sub in &subs {
        for &index in &sub.indices {
            let task = format!("{}_{index}", sub.array);
            let state = match queue.get(&task).map(String::as_str) {
                Some("RUNNING" | "COMPLETING" | "CONFIGURING" | "STAGE_OUT") => State::Running,
                Some(_) => State::Pending,
                None => {
                    let log = plan
                        .sweep_dir()
                        .join("logs")
                        .join(format!("{}_{index}.out", sub.array));
                    let why = status::last_line(&log).unwrap_or_else(|| {
                        format!("no output in {} (did the inputs job fail?)", log.display())
                    });
                    match accounting.get(&task) {
                        Some(state) => State::Failed(format!("{state}: {why}")),
                        None => State::Failed(why),
                    }
                }
            };
            // A later submission of the same run replaces what an earlier one said.
            states.insert(index, state);
        }
    }
    Ok(states)
}

/// `sacct`'s state per array task (`CANCELLED`, `TIMEOUT`, ...), where accounting is on;
/// empty where it is not.
fn sacct_states(subs: &[Submission]) -> BTreeMap<String, String> {
    let ids: Vec<&str> = subs.iter().map(|s| s.array.as_str()).collect();
    let Ok(output) = Command::new("sacct")
        .args(["-n", "-P", "-X", "-o", "JobID,State", "-j", &ids.join(",")])
        .output()
    else {
        return BTreeMap::new();
    };
    if !output.status.success() {
        return BTreeMap::new();
    }
    String::from_utf8_lossy(&output.stdout)
        .lines()
        .filter_map(|l| l.split_once('|'))
        .map(|(id, state)| (id.trim().to_string(), state.trim().to_string()))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_specs_compress_runs_of_indices() {
        assert_eq!(array_spec(&[0, 1, 2, 3, 5, 7, 8, 9]), "0-3,5,7-9");
        assert_eq!(array_spec(&[4]), "4");
        assert_eq!(array_spec(&[3, 1, 2]), "1-3");
    }

    #[test]
    fn quotes_survive_bash() {
        assert_eq!(quote("a'b"), r"'a'\''b'");
    }
}
