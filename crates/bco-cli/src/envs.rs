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
            "{:<26} {:<44} {:<32} {:>10}",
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
                "{:<26} {:<44} {:<32} {:>10}",
                spec.id,
                short(&env.observation_space().describe(), 44),
                short(&env.action_space().describe(), 32),
                spec.max_episode_steps
            );
        }
    }
    Ok(())
}

/// Long box bounds are cut for the table, in the bounds, so that the shape and the dtype (the
/// tail `, (17,), float32)` of Gymnasium's `Box(low, high, shape, dtype)`) stay whole; `--json`
/// has them all.
fn short(s: &str, width: usize) -> String {
    let n = s.chars().count();
    if n <= width {
        return s.to_string();
    }
    // The tail from the shape on: the last ", (" of the description.
    let tail = s.rfind(", (").map_or("", |i| &s[i..]);
    let tail_len = tail.chars().count();
    let head_len = width.saturating_sub(tail_len + 1);
    if head_len < 4 {
        let cut: String = s.chars().take(width - 1).collect();
        return format!("{cut}…");
    }
    let head: String = s.chars().take(head_len).collect();
    format!("{head}…{tail}")
}

#[cfg(test)]
mod tests {
    use super::short;

    #[test]
    fn short_keeps_the_shape_and_the_dtype() {
        let long =
            "Box([-4.8, -inf, -0.41887903, -inf], [4.8, inf, 0.41887903, inf], (4,), float32)";
        let cut = short(long, 44);
        assert_eq!(cut.chars().count(), 44, "{cut}");
        assert!(cut.starts_with("Box([-4.8, -inf,"), "{cut}");
        assert!(cut.ends_with("…, (4,), float32)"), "{cut}");
        assert_eq!(short("Discrete(2)", 44), "Discrete(2)");
        assert_eq!(short("abcdefghij", 5), "abcd…");
    }
}
