//! Parkour (parkour-multi-expert-distillation.md): expert skills on their own courses.
//!
//! ```text
//! # the walk expert from scratch (runs/parkour_walk/<stamp>/)
//! cargo run --release --example parkour -- expert walk
//! # another skill's expert, warm-started from the walk expert (same observation layout)
//! cargo run --release --example parkour -- expert climb --init runs/parkour_walk/<stamp>/checkpoints/model_<it>.safetensors
//! # evaluate a saved expert on its own course (every difficulty row)
//! cargo run --release --example parkour -- expert climb --eval runs/parkour_climb/<stamp>/checkpoints/model_<it>.safetensors
//! ```
//! Skills: walk, climb, climb_down, jump, tables, rock_pile, low_wall, beams, stepping_stones.
//! Every flag after the skill is the usual training flag set (`--minutes`, `--seed`, `--config`,
//! …). An expert trains on a terrain of its course only (10 difficulty rows, curriculum on
//! success) with the task's default config; `eval.json` holds the success rate per row
//! (10 episodes each) and over the rows of difficulty ≥ 0.5; `rollout.gif` films row 5.

mod common;

use clap::Parser;
use common::Defaults;
use common::legged::TaskExample;
use legged_rl::envs::legged::Task;
use legged_rl::envs::tasks::parkour::{self, Parkour, SkillEval, parkour_terrain};
use legged_rl::sim::Terrain;
use legged_rl::sim::terrain::Skill;
use legged_rl::viz::RolloutVideo;
use legged_rl::{Error, Result};
use std::sync::OnceLock;

/// The skill of this process (the example's hooks are plain functions).
static SKILL: OnceLock<Skill> = OnceLock::new();

fn skill() -> Skill {
    *SKILL.get().expect("set in main")
}

fn print(r: &SkillEval) {
    let per: Vec<String> = r.per_level.iter().map(|l| format!("{:.3} m {:.0} %", l.height, 100.0 * l.success_rate)).collect();
    println!("parkour eval ({}): success per row: {}", r.skill, per.join(", "));
    println!("parkour eval ({}): success {:.1} %, falls {:.1} % over rows 5-9", r.skill, 100.0 * r.success_rate, 100.0 * r.fall_rate);
}

fn expert(args: Vec<String>) -> Result<()> {
    let example = TaskExample::<Parkour, SkillEval> {
        defaults: Defaults { steps: 200_000_000, minutes: Some(30.0), envs: 256, threads: 2 },
        evaluate: |cfg, seed, policy| parkour::evaluate_skill(cfg, skill(), 5..10, 10, seed, policy),
        print,
        video: RolloutVideo { seconds: 10.0, command: None, ..RolloutVideo::default() },
        pictures: |_, _| Ok(()),
        tune: |c| {
            c.runner.task = format!("parkour_{}", skill().name());
            let mut env = Parkour::default_config();
            env.sim.terrain = Terrain::Grid(parkour_terrain(10, &[skill()], 8.0));
            c.env = toml::Table::try_from(env).expect("task configs serialize to TOML");
        },
        attach: |_| Ok(()),
        prepare: |env| env.set_level(5),
    };
    example.run(common::Args::parse_from(args))
}

fn run() -> Result<()> {
    let argv: Vec<String> = std::env::args().collect();
    let usage = "usage: parkour expert <skill> [training flags]  (skills: walk, climb, climb_down, jump, tables, rock_pile, low_wall, beams, stepping_stones)";
    let bad = |msg: String| Error::Config { field: "parkour".into(), msg: format!("{msg}; {usage}") };
    match argv.get(1).map(String::as_str) {
        Some("expert") => {
            let name = argv.get(2).ok_or_else(|| bad("no skill given".into()))?;
            let s = Skill::from_name(name).filter(|s| *s != Skill::Line).ok_or_else(|| bad(format!("unknown skill `{name}`")))?;
            SKILL.set(s).expect("set once");
            let rest: Vec<String> = std::iter::once(format!("parkour expert {name}")).chain(argv[3..].iter().cloned()).collect();
            expert(rest)
        }
        Some(other) => Err(bad(format!("unknown stage `{other}`"))),
        None => Err(bad("no stage given".into())),
    }
}

fn main() -> std::process::ExitCode {
    common::report(run())
}
