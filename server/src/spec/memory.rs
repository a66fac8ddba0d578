//! What a job's learner will allocate, checked against the server's per-job
//! budget (`--max-job-memory`) before anything is allocated: the replay ring is
//! allocated whole when the learner starts, so an unbounded `sac.buffer_size` or
//! `sac.hidden` would otherwise abort the server.

use super::{ResolvedSpec, SpecError};

/// f32 everywhere.
const FLOAT: u64 = 4;
/// Copies of each SAC parameter: the value, its gradient and Adam's two moments.
const PER_PARAMETER: u64 = 4;
/// Activations kept per hidden unit and batch row, forward and backward, over the
/// actor, the twin critic and its target.
const PER_ACTIVATION: u64 = 16;

/// The learner's memory by the spec field that sets it, in bytes, for
/// observations of `obs_dim` and actions of `act_dim` coordinates.
pub fn estimate(spec: &ResolvedSpec, obs_dim: u32, act_dim: u32) -> [(&'static str, u64); 3] {
    let (d, k) = (obs_dim as u64, act_dim as u64);
    let rows = spec.sac.buffer_size.min(spec.total_env_steps.saturating_add(spec.rollout.batch_steps as u64));
    // obs, next_obs, action, reward, terminated.
    let replay = rows.saturating_mul((2 * d + k + 2) * FLOAT);
    let hidden: Vec<u64> = spec.sac.hidden.iter().map(|&h| h as u64).collect();
    let params = |input: u64, output: u64| {
        let widths: Vec<u64> = std::iter::once(input).chain(hidden.iter().copied()).chain([output]).collect();
        widths.windows(2).map(|w| w[0].saturating_mul(w[1]).saturating_add(w[1])).fold(0u64, u64::saturating_add)
    };
    // The actor (mean and log-std heads), two critics and their two targets.
    let weights = params(d, 2 * k).saturating_add(4u64.saturating_mul(params(d + k, 1)));
    let networks = weights.saturating_mul(PER_PARAMETER * FLOAT);
    let activations = (spec.sac.batch_size as u64).saturating_mul(hidden.iter().sum::<u64>()).saturating_mul(PER_ACTIVATION * FLOAT);
    [("sac.buffer_size", replay), ("sac.hidden", networks), ("sac.batch_size", activations)]
}

/// Refuses a job whose learner would need more than `budget` bytes, naming the
/// field that costs the most.
pub fn check(spec: &ResolvedSpec, obs_dim: u32, act_dim: u32, budget: u64) -> Result<(), SpecError> {
    let parts = estimate(spec, obs_dim, act_dim);
    let total = parts.iter().fold(0u64, |sum, (_, b)| sum.saturating_add(*b));
    if total <= budget {
        return Ok(());
    }
    let (field, bytes) = parts.iter().max_by_key(|(_, b)| *b).copied().unwrap_or(("sac.buffer_size", 0));
    Err(SpecError {
        field: field.into(),
        problem: format!(
            "the learner would need {} ({total} bytes; this field {bytes}), over the server's --max-job-memory of {} ({budget} bytes); lower {field}",
            human(total),
            human(budget)
        ),
    })
}

/// Bytes in GiB or MiB, for messages.
pub fn human(bytes: u64) -> String {
    const MIB: f64 = 1024.0 * 1024.0;
    match bytes as f64 / MIB {
        m if m >= 1024.0 => format!("{:.1} GiB", m / 1024.0),
        m => format!("{m:.1} MiB"),
    }
}

/// Parses a size flag: bytes, or a number with KiB, MiB or GiB.
pub fn parse_size(s: &str) -> Result<u64, String> {
    let s = s.trim();
    let (number, unit) = match s.find(|c: char| c.is_ascii_alphabetic()) {
        Some(i) => (&s[..i], &s[i..]),
        None => (s, ""),
    };
    let scale: u64 = match unit.trim() {
        "" | "B" => 1,
        "KiB" => 1 << 10,
        "MiB" => 1 << 20,
        "GiB" => 1 << 30,
        other => return Err(format!("unknown unit `{other}` in `{s}`; use bytes, KiB, MiB or GiB")),
    };
    let n: f64 = number.trim().parse().map_err(|_| format!("`{s}` is not a size such as 4GiB"))?;
    if !n.is_finite() || n <= 0.0 {
        return Err(format!("`{s}` must be a positive size"));
    }
    Ok((n * scale as f64) as u64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{parse_toml, resolve};

    fn spec(extra: &str) -> ResolvedSpec {
        spec_of(1_000_000, extra)
    }

    fn spec_of(total_env_steps: u64, extra: &str) -> ResolvedSpec {
        resolve(&parse_toml(&format!("kind = \"rl\"\nenv = \"E-v0\"\ntotal_env_steps = {total_env_steps}\n{extra}")).unwrap(), None).unwrap()
    }

    #[test]
    fn the_estimate_matches_hand_counts() {
        // 1 000 rows (buffer_size) of obs 3, act 1: 1 000 · (2·3 + 1 + 2) · 4 bytes.
        let s = spec("[sac]\nhidden = [4]\nbatch_size = 10\nbuffer_size = 1000\n");
        let [(_, replay), (_, networks), (_, activations)] = estimate(&s, 3, 1);
        assert_eq!(replay, 36_000);
        // Actor 3→4→2: 16 + 10 = 26; each critic 4→4→1: 20 + 5 = 25, four of them: 126 weights · 16 bytes.
        assert_eq!(networks, 126 * 16);
        assert_eq!(activations, 10 * 4 * 64);
    }

    #[test]
    fn an_oversized_job_is_refused_naming_the_field_and_the_bytes() {
        let huge = "[sac]\nbuffer_size = 1000000000000\n";
        let err = check(&spec_of(1_000_000_000_000, huge), 17, 6, 4 << 30).unwrap_err();
        assert_eq!(err.field, "sac.buffer_size");
        assert!(err.problem.contains("over the server's --max-job-memory of 4.0 GiB (4294967296 bytes)"), "{err}");
        // total_env_steps caps the ring: 1 000 000 + one batch of rows is what gets allocated.
        assert!(check(&spec(huge), 17, 6, 1 << 30).is_ok());
        let wide = spec("[sac]\nhidden = [4096, 4096, 4096, 4096, 4096, 4096, 4096, 4096]\nbuffer_size = 1000\n");
        assert_eq!(check(&wide, 17, 6, 1 << 30).unwrap_err().field, "sac.hidden");
    }

    #[test]
    fn sizes_parse_with_their_units() {
        assert_eq!(parse_size("4GiB"), Ok(4 << 30));
        assert_eq!(parse_size("512 MiB"), Ok(512 << 20));
        assert_eq!(parse_size("1000"), Ok(1000));
        assert!(parse_size("4GB").unwrap_err().contains("unknown unit `GB`"));
        assert!(parse_size("-1").is_err() && parse_size("lots").is_err());
    }
}
