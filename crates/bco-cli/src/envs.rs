//! `bco envs`: the registered environments.

use anyhow::Result;

#[derive(clap::Args, Debug)]
pub struct Args {
    /// Print one JSON object per env instead of a table.
    #[arg(long)]
    json: bool,
}

pub fn run(args: Args) -> Result<()> {
    if !args.json {
        println!(
            "{:<26} {:<44} {:<28} {:>10}",
            "id", "observation space", "action space", "time limit"
        );
    }
    for spec in bco_envs::registry() {
        let env = spec.make()?;
        if args.json {
            let line = serde_json::json!({
                "id": spec.id,
                "observation_space": env.observation_space(),
                "action_space": env.action_space(),
                "max_episode_steps": spec.max_episode_steps,
                "reward_threshold": spec.reward_threshold,
            });
            println!("{line}");
        } else {
            println!(
                "{:<26} {:<44} {:<28} {:>10}",
                spec.id,
                short(&env.observation_space().describe(), 44),
                short(&env.action_space().describe(), 28),
                spec.max_episode_steps
            );
        }
    }
    Ok(())
}

/// Long box bounds are cut for the table; `--json` has them whole.
fn short(s: &str, width: usize) -> String {
    if s.chars().count() <= width {
        s.to_string()
    } else {
        let cut: String = s.chars().take(width - 1).collect();
        format!("{cut}…")
    }
}
