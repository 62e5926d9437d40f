//! `cargo xtask task FILE.toml`: show a task model.

use std::path::Path;

use crate::Args;
use crate::files::load_task;

/// Runs the command with its arguments (after the command name).
///
/// # Errors
/// Bad arguments, files or settings, with a message naming them.
pub fn main(args: &[String]) -> anyhow::Result<()> {
    let a = Args::parse(args, &["--samples", "--seed"], &[])?;
    let [file] = a.positional.as_slice() else {
        anyhow::bail!("task: give exactly one task file");
    };
    let samples: usize = a.value("--samples")?.unwrap_or(5);
    let seed: u64 = a.value("--seed")?.unwrap_or(0);
    let task = load_task(Path::new(file))?;
    println!("task `{}` from {file}", task.name());
    print!("{task}");
    println!("leaves: {}", task.n_leaves());
    println!("trajectories: {}", task.trajectory_count());
    let behaviours = task.behaviours();
    println!("behaviours: {}", if behaviours.is_empty() { "(none)".to_owned() } else { behaviours.join(", ") });
    let chain_states =
        task.execution_chain(1_000_000).map(|c| c.len().to_string()).unwrap_or_else(|_| "> 1000000".into());
    println!("execution states: {chain_states}");
    if samples > 0 {
        println!("sampled trajectories (seed {seed}), each leaf with the behaviours due (rules included):");
    }
    let mut rng = obsgen::seed::rng(seed);
    for i in 0..samples {
        let t = task.sample(&mut rng);
        let due = task.behaviours_along(&t);
        let labels: usize = due.iter().map(Vec::len).sum();
        let steps: Vec<String> = t
            .iter()
            .zip(&due)
            .map(|(&l, due)| {
                let name = &task.leaves()[l].name;
                if due.is_empty() { name.clone() } else { format!("{name} [{}]", due.join(", ")) }
            })
            .collect();
        println!("  {}. p = {:.6e}, {labels} labels  {}", i + 1, task.probability(&t), steps.join(" > "));
    }
    Ok(())
}
