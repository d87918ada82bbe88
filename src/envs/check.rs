//! [`check_env`]: runs an env through the [`Env`] contract and lists every way it breaks it.
//!
//! The checker plays two identical scripted sessions, one through the buffer methods and one
//! through the allocating methods:
//! `reset(Some(seed))`, random actions until the first episode ends (or one step past the
//! time limit), `reset(None)`, more random actions with a `reset(None)` after every episode
//! end. It checks every observation, reward and flag on the way, then compares the two
//! sessions bit for bit. A panic inside the env is caught and reported as a failure.

use std::fmt;
use std::panic::{AssertUnwindSafe, catch_unwind};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::env::{Env, Space};
use crate::error::{Error, Result};

/// Settings of [`check_env_with`].
#[derive(Debug, Clone)]
pub struct CheckOptions {
    /// Seed passed to the first `reset`, and (mixed) to the random actions. Default 12345.
    pub seed: u64,
    /// Upper bound on the steps of the first phase (which otherwise runs until the first
    /// episode ends, or one step past the time limit). Default 2000.
    pub max_steps: usize,
    /// Steps of the second phase, after `reset(None)`. Default 64.
    pub extra_steps: usize,
    /// Relative tolerance of `reward == Σ terms`, scaled by `max(1, |reward|, Σ|term|)`.
    /// Default 1e-5.
    pub rel_tol: f64,
}

impl Default for CheckOptions {
    fn default() -> Self {
        CheckOptions { seed: 12345, max_steps: 2000, extra_steps: 64, rel_tol: 1e-5 }
    }
}

/// Everything [`check_env_with`] found wrong; empty when the env passes.
#[derive(Debug, Clone, Default)]
pub struct CheckReport {
    /// One message per kind of failure: what failed and where (the first occurrence), with
    /// the number of further occurrences.
    pub failures: Vec<String>,
    kinds: Vec<(&'static str, usize)>,
}

impl CheckReport {
    /// Whether the env passed every check.
    pub fn is_ok(&self) -> bool {
        self.failures.is_empty()
    }

    fn fail(&mut self, kind: &'static str, msg: String) {
        if let Some(k) = self.kinds.iter_mut().find(|k| k.0 == kind) {
            k.1 += 1;
        } else {
            self.kinds.push((kind, 0));
            self.failures.push(format!("[{kind}] {msg}"));
        }
    }

    fn finish(mut self) -> Self {
        for (msg, (_, more)) in self.failures.iter_mut().zip(&self.kinds) {
            if *more > 0 {
                msg.push_str(&format!(" (and {more} more like this)"));
            }
        }
        self
    }
}

impl fmt::Display for CheckReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.is_ok() {
            return write!(f, "env passed all checks");
        }
        write!(f, "env failed {} check(s):", self.failures.len())?;
        for m in &self.failures {
            write!(f, "\n  {m}")?;
        }
        Ok(())
    }
}

/// Checks `env` with [`CheckOptions::default`]. The error is [`Error::Invalid`] with one line
/// per failed check.
pub fn check_env(env: &mut dyn Env) -> Result<()> {
    let report = check_env_with(env, &CheckOptions::default());
    if report.is_ok() { Ok(()) } else { Err(Error::invalid("check_env", report.to_string())) }
}

/// Checks `env` against the [`Env`] contract and returns every failure found:
/// well-formed spaces and reward-term names; observations (and privileged observations) of
/// the right length, fully written, finite and inside their space after every reset and step;
/// finite rewards equal to the sum of the terms; no `failed` flag under random actions;
/// `truncated` exactly at the time limit and never elsewhere; and bit-identical sessions from
/// the same seed, through the buffer and the allocating methods alike.
pub fn check_env_with(env: &mut dyn Env, opts: &CheckOptions) -> CheckReport {
    let mut rep = CheckReport::default();
    let obs_space = env.observation_space();
    let act_space = env.action_space();
    let priv_space = env.privileged_space();
    for (name, space) in [("observation space", Some(&obs_space)), ("action space", Some(&act_space))]
        .into_iter()
        .chain([("privileged space", priv_space.as_ref())])
    {
        for p in space.map(Space::problems).unwrap_or_default() {
            rep.fail(name, p);
        }
    }
    let names = env.reward_terms().to_vec();
    for (i, n) in names.iter().enumerate() {
        if n.is_empty() {
            rep.fail("terms", format!("reward term {i} has an empty name"));
        } else if names[..i].contains(n) {
            rep.fail("terms", format!("reward term `{n}` is listed twice"));
        }
    }
    if env.max_episode_steps() == Some(0) {
        rep.fail("limit", "max_episode_steps is Some(0); use None for no limit".into());
    }
    if !rep.is_ok() {
        return rep.finish();
    }

    let limit = env.max_episode_steps();
    let n1 = limit.map_or(opts.max_steps, |l| l + 1).min(opts.max_steps);
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0xC0FF_EE00_D15E_A5E5);
    let actions: Vec<Vec<f32>> = (0..n1 + opts.extra_steps).map(|_| act_space.sample(&mut rng)).collect();
    let ctx = Ctx { obs_space: &obs_space, priv_space: priv_space.as_ref(), names: &names, limit };

    let a = session(env, &ctx, opts, &actions, n1, false, &mut rep);
    let b = session(env, &ctx, opts, &actions, n1, true, &mut rep);
    compare(&a, &b, &mut rep);
    rep.finish()
}

struct Ctx<'a> {
    obs_space: &'a Space,
    priv_space: Option<&'a Space>,
    names: &'a [&'static str],
    limit: Option<usize>,
}

/// One reset or step as seen by the checker.
#[derive(Debug, Clone)]
struct Record {
    at: String,
    obs: Vec<f32>,
    privileged: Vec<f32>,
    reward: f32,
    terms: Vec<f32>,
    flags: [bool; 3],
}

fn panic_text(p: Box<dyn std::any::Any + Send>) -> String {
    p.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| p.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "non-string panic payload".into())
}

fn first_bad(space: &Space, x: &[f32]) -> Option<String> {
    if x.len() != space.dim() {
        return Some(format!("has length {} but the space has dim {}", x.len(), space.dim()));
    }
    if let Some(i) = x.iter().position(|v| !v.is_finite()) {
        return Some(format!("[{i}] = {} (not written, or not finite)", x[i]));
    }
    if space.contains(x) {
        return None;
    }
    match space {
        Space::Box { low, high } => {
            let i = (0..x.len()).find(|&i| !(x[i] >= low[i] && x[i] <= high[i]))?;
            Some(format!("[{i}] = {} outside [{}, {}]", x[i], low[i], high[i]))
        }
        Space::Discrete(n) => Some(format!("= {} is not an index in 0..{n}", x[0])),
    }
}

/// Plays one scripted session; checks each record as it comes. `alloc` selects the
/// allocating methods instead of the buffer methods. Stops at the first panic.
fn session(
    env: &mut dyn Env,
    ctx: &Ctx<'_>,
    opts: &CheckOptions,
    actions: &[Vec<f32>],
    n1: usize,
    alloc: bool,
    rep: &mut CheckReport,
) -> Vec<Record> {
    let via = if alloc { "reset/step" } else { "reset_into/step_into" };
    let mut out = Vec::new();
    let (mut episode, mut ep_t) = (0usize, 0usize);

    let do_reset = |env: &mut dyn Env, seed: Option<u64>, at: String, rep: &mut CheckReport| {
        let res = catch_unwind(AssertUnwindSafe(|| {
            let obs = if alloc {
                env.reset(seed)
            } else {
                let mut o = vec![f32::NAN; ctx.obs_space.dim()];
                env.reset_into(seed, &mut o);
                o
            };
            (obs, privileged(env, ctx, alloc))
        }));
        match res {
            Ok((obs, privileged)) => {
                let rec = Record { at, obs, privileged, reward: 0.0, terms: vec![], flags: [false; 3] };
                check_obs(ctx, &rec, via, rep);
                Some(rec)
            }
            Err(p) => {
                rep.fail("panic", format!("{at}: {via} panicked: {}", panic_text(p)));
                None
            }
        }
    };

    let seed = Some(opts.seed);
    let Some(r) = do_reset(env, seed, format!("reset(Some({}))", opts.seed), rep) else {
        return out;
    };
    out.push(r);
    for (t, action) in actions.iter().enumerate() {
        if t == n1 {
            let Some(r) = do_reset(env, None, format!("reset(None) after step {t}"), rep) else {
                return out;
            };
            out.push(r);
            (episode, ep_t) = (episode + 1, 0);
        }
        ep_t += 1;
        let at = format!("step {} (episode {episode}, episode step {ep_t})", t + 1);
        let res = catch_unwind(AssertUnwindSafe(|| {
            if alloc {
                let r = env.step(action);
                let p = r.info.privileged.unwrap_or_default();
                (r.obs, r.reward, r.info.terms, [r.terminated, r.truncated, r.info.failed], p)
            } else {
                let mut o = vec![f32::NAN; ctx.obs_space.dim()];
                let mut terms = vec![f32::NAN; ctx.names.len()];
                let s = env.step_into(action, &mut o, &mut terms);
                let p = privileged(env, ctx, false);
                (o, s.reward, terms, [s.terminated, s.truncated, s.failed], p)
            }
        }));
        let (obs, reward, terms, flags, privileged) = match res {
            Ok(v) => v,
            Err(p) => {
                rep.fail("panic", format!("{at}: {via} panicked: {}", panic_text(p)));
                return out;
            }
        };
        let rec = Record { at, obs, privileged, reward, terms, flags };
        check_obs(ctx, &rec, via, rep);
        check_step(ctx, &rec, ep_t, opts.rel_tol, rep);
        let ended = flags[0] || flags[1];
        out.push(rec);
        if ended && t + 1 < actions.len() && t + 1 != n1 {
            let at = format!("reset(None) after step {}", t + 1);
            let Some(r) = do_reset(env, None, at, rep) else {
                return out;
            };
            out.push(r);
            (episode, ep_t) = (episode + 1, 0);
        }
    }
    out
}

fn privileged(env: &dyn Env, ctx: &Ctx<'_>, alloc: bool) -> Vec<f32> {
    match (ctx.priv_space, alloc) {
        (None, _) => Vec::new(),
        (Some(_), true) => env.privileged_obs().unwrap_or_default(),
        (Some(s), false) => {
            let mut p = vec![f32::NAN; s.dim()];
            env.privileged_obs_into(&mut p);
            p
        }
    }
}

fn check_obs(ctx: &Ctx<'_>, rec: &Record, via: &str, rep: &mut CheckReport) {
    if let Some(why) = first_bad(ctx.obs_space, &rec.obs) {
        rep.fail("observation", format!("{}: observation from {via} {why}", rec.at));
    }
    if let Some(space) = ctx.priv_space
        && let Some(why) = first_bad(space, &rec.privileged)
    {
        rep.fail("privileged", format!("{}: privileged observation {why}", rec.at));
    }
}

fn check_step(ctx: &Ctx<'_>, rec: &Record, ep_t: usize, tol: f64, rep: &mut CheckReport) {
    let at = &rec.at;
    if !rec.reward.is_finite() {
        rep.fail("reward", format!("{at}: reward is {}", rec.reward));
    }
    if rec.flags[2] {
        rep.fail("failed", format!("{at}: the env reported `failed` under random actions"));
    }
    if rec.terms.len() != ctx.names.len() {
        rep.fail("terms", format!("{at}: {} reward terms returned, {} declared", rec.terms.len(), ctx.names.len()));
    } else if !ctx.names.is_empty() {
        if let Some(i) = rec.terms.iter().position(|v| !v.is_finite()) {
            rep.fail("terms", format!("{at}: term `{}` = {} (not written, or not finite)", ctx.names[i], rec.terms[i]));
        } else {
            let sum: f64 = rec.terms.iter().map(|&v| v as f64).sum();
            let scale = rec.terms.iter().map(|v| v.abs() as f64).sum::<f64>().max(1.0);
            let scale = scale.max(rec.reward.abs() as f64);
            if (rec.reward as f64 - sum).abs() > tol * scale {
                let list: Vec<String> = ctx.names.iter().zip(&rec.terms).map(|(n, v)| format!("{n}={v}")).collect();
                rep.fail("reward-sum", format!("{at}: reward {} != sum of terms {sum} ({})", rec.reward, list.join(", ")));
            }
        }
    }
    let truncated = rec.flags[1];
    match ctx.limit {
        None if truncated => rep.fail("truncation", format!("{at}: truncated, but the env has no time limit (max_episode_steps None)")),
        Some(l) if truncated && ep_t != l => {
            rep.fail("truncation", format!("{at}: truncated after {ep_t} steps, but the time limit is {l}"))
        }
        Some(l) if !truncated && ep_t == l => {
            rep.fail("truncation", format!("{at}: the episode reached the time limit {l} without `truncated`"))
        }
        _ => {}
    }
}

fn same(a: &[f32], b: &[f32]) -> bool {
    a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
}

fn compare(a: &[Record], b: &[Record], rep: &mut CheckReport) {
    let what = "the session through reset/step differs from the identical session through \
                reset_into/step_into (non-deterministic reset or step, or inconsistent overrides)";
    for (x, y) in a.iter().zip(b) {
        let diff = if !same(&x.obs, &y.obs) {
            Some(format!("observation {:?} vs {:?}", x.obs, y.obs))
        } else if x.reward.to_bits() != y.reward.to_bits() {
            Some(format!("reward {} vs {}", x.reward, y.reward))
        } else if !same(&x.terms, &y.terms) {
            Some(format!("terms {:?} vs {:?}", x.terms, y.terms))
        } else if x.flags != y.flags {
            Some(format!("[terminated, truncated, failed] {:?} vs {:?}", x.flags, y.flags))
        } else if !same(&x.privileged, &y.privileged) {
            Some("privileged observation".to_string())
        } else {
            None
        };
        if let Some(d) = diff {
            rep.fail("determinism", format!("{}: {what}: {d}", x.at));
            return;
        }
    }
    if a.len() != b.len() {
        rep.fail("determinism", format!("{what}: {} vs {} records", a.len(), b.len()));
    }
}

#[cfg(test)]
#[path = "check_tests.rs"]
mod tests;
