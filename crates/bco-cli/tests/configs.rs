//! Every config shipped under configs/ parses (unknown keys are errors) and validates, so
//! that the commands README shows with them start. (Here, not in `bco`, because the CLI
//! builds the MuJoCo envs by default and some configs use them.)

use std::path::{Path, PathBuf};

use bco::experiment::ExperimentConfig;
use bco_rl::config::ExpertConfig;

fn tomls(dir: &str) -> Vec<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../..")
        .join(dir);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .expect("configs folder")
        .map(|e| e.expect("entry").path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    files.sort();
    files
}

#[test]
fn shipped_experiment_configs_parse_and_validate() {
    let files = tomls("configs");
    assert!(files.len() >= 5, "{files:?}");
    for f in files {
        let text = std::fs::read_to_string(&f).expect("read");
        let c = ExperimentConfig::from_toml(&text, &f).unwrap_or_else(|e| panic!("{e}"));
        c.validate()
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
    }
}

#[test]
fn shipped_expert_configs_parse_and_validate() {
    let files = tomls("configs/experts");
    assert!(files.len() >= 5, "{files:?}");
    for f in files {
        let text = std::fs::read_to_string(&f).expect("read");
        let c = ExpertConfig::from_toml(&text, &f).unwrap_or_else(|e| panic!("{e}"));
        c.validate()
            .unwrap_or_else(|e| panic!("{}: {e}", f.display()));
    }
}
