//! The IRL outer loop of one job as a phase machine (docs/algorithms.md §4): SAC
//! trains on the current `r_θ` for the iteration's env steps, then the agent's
//! trajectories are rolled out, and then the critic and the reward take their
//! steps on them. The learner drives it; this keeps its state and its clock.

use super::link::EpisodeData;
use crate::irl::trainer::{IrlLosses, IrlTrainer};
use std::time::Instant;
use tch::Tensor;

/// Where the current iteration is.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Phase {
    /// SAC updates on the current reward, until the iteration's env steps are in.
    Sac,
    /// The agent trajectories of this policy version are out on the workers.
    Rollouts { version: u64 },
}

pub struct IrlLoop {
    pub trainer: IrlTrainer,
    /// Iterations completed.
    pub iteration: u32,
    pub phase: Phase,
    /// Agent trajectories per iteration, and their shape: horizon and observation width.
    trajectories: usize,
    horizon: usize,
    obs_dim: usize,
    episodes: Vec<EpisodeData>,
    clock: IterationClock,
}

/// What one completed iteration reports: its number, losses and phase times.
pub struct IterationReport {
    pub iteration: u32,
    pub losses: IrlLosses,
    /// `time/*` tags and their seconds.
    pub times: Vec<(&'static str, f64)>,
}

/// Wall-clock time of the current iteration's phases. Not saved in checkpoints:
/// after a resume the first iteration counts from the restart.
struct IterationClock {
    /// When the iteration began: the previous one's end, or the learner's start.
    started: Instant,
    /// Seconds spent inside SAC updates in this iteration.
    sac_updates_s: f64,
    /// When the agent trajectories were requested (the end of the SAC phase).
    rollouts_from: Option<Instant>,
}

impl IterationClock {
    fn start() -> Self {
        Self { started: Instant::now(), sac_updates_s: 0.0, rollouts_from: None }
    }
}

impl IrlLoop {
    pub fn new(trainer: IrlTrainer, trajectories: u32, horizon: u32, obs_dim: u32) -> Self {
        Self {
            trainer,
            iteration: 0,
            phase: Phase::Sac,
            trajectories: trajectories as usize,
            horizon: horizon as usize,
            obs_dim: obs_dim as usize,
            episodes: Vec::new(),
            clock: IterationClock::start(),
        }
    }

    pub fn add_sac_time(&mut self, seconds: f64) {
        self.clock.sac_updates_s += seconds;
    }

    /// The SAC phase has ended: the agent trajectories of `version` were asked for.
    pub fn rollouts_asked(&mut self, version: u64) {
        self.phase = Phase::Rollouts { version };
        self.clock.rollouts_from = Some(Instant::now());
    }

    /// Takes one agent episode. When the iteration's last one is in, returns their
    /// states `s_1..s_T` as `[N, T, d]`, as the expert data holds them. Episodes of
    /// an older policy, or outside the rollout phase, are dropped.
    pub fn take(&mut self, e: EpisodeData) -> Option<Tensor> {
        let Phase::Rollouts { version } = self.phase else { return None };
        if e.policy_version < version {
            return None;
        }
        self.episodes.push(e);
        if self.episodes.len() < self.trajectories {
            return None;
        }
        let d = self.obs_dim;
        let states: Vec<f32> = self.episodes.drain(..).flat_map(|ep| ep.obs.into_iter().skip(d)).collect();
        Some(Tensor::from_slice(&states).view([self.trajectories as i64, self.horizon as i64, d as i64]))
    }

    /// The critic and reward steps on the agent's states; the next iteration's SAC phase begins.
    pub fn iterate(&mut self, agent: &Tensor, rng: &mut impl rand::Rng) -> IterationReport {
        let rollouts_to = Instant::now();
        let (losses, times) = self.trainer.iterate(agent, rng);
        self.iteration += 1;
        self.phase = Phase::Sac;
        let clock = std::mem::replace(&mut self.clock, IterationClock::start());
        let sac_to = clock.rollouts_from.unwrap_or(rollouts_to);
        IterationReport {
            iteration: self.iteration,
            losses,
            times: vec![
                ("time/iteration_s", clock.started.elapsed().as_secs_f64()),
                ("time/sac_phase_s", sac_to.saturating_duration_since(clock.started).as_secs_f64()),
                ("time/sac_updates_s", clock.sac_updates_s),
                ("time/rollouts_s", rollouts_to.saturating_duration_since(sac_to).as_secs_f64()),
                ("time/critic_s", times.critic_s),
                ("time/reward_s", times.reward_s),
            ],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::spec::{parse_toml, resolve};
    use rand::SeedableRng;

    fn irl_loop() -> IrlLoop {
        let text = "kind = \"irl\"\nenv = \"stirl/PointMaze-v0\"\ndataset = \"d\"\nhorizon = 2\n[irl]\ndisc_iters = 2\ndisc_batch = 4\n";
        let settings = resolve(&parse_toml(text).unwrap(), None).unwrap().irl.unwrap();
        let expert = Tensor::from_slice(&[0.5f32, 0.5, 0.6, 0.6]).view([1, 2, 2]);
        IrlLoop::new(IrlTrainer::new(settings, expert, tch::Device::Cpu), 2, 2, 2)
    }

    /// An episode of `version` with states (k, k), (k+1, k+1), (k+2, k+2): s_0 first.
    fn episode(version: u64, k: f32) -> EpisodeData {
        EpisodeData {
            policy_version: version,
            obs: vec![k, k, k + 1.0, k + 1.0, k + 2.0, k + 2.0],
            actions: vec![0.0; 4],
            rewards: vec![0.0; 2],
            terminated: vec![0; 2],
            length: 2,
            episode_return: 0.0,
            success: None,
        }
    }

    #[test]
    fn an_iteration_takes_its_trajectories_then_goes_back_to_sac() {
        let mut l = irl_loop();
        assert!(l.take(episode(1, 0.0)).is_none(), "no rollouts were asked for in the SAC phase");
        l.rollouts_asked(5);
        assert!(l.take(episode(4, 0.0)).is_none(), "an older policy's episode is dropped");
        assert!(l.take(episode(5, 0.0)).is_none());
        let agent = l.take(episode(6, 10.0)).expect("the second trajectory completes the iteration");
        // s_1..s_T of each: the initial state is dropped.
        assert_eq!(Vec::<f32>::try_from(agent.flatten(0, -1)).unwrap(), [1.0, 1.0, 2.0, 2.0, 11.0, 11.0, 12.0, 12.0]);
        let report = l.iterate(&agent, &mut rand::rngs::StdRng::seed_from_u64(0));
        assert_eq!((report.iteration, l.iteration, l.phase), (1, 1, Phase::Sac));
        assert!(report.losses.reward.is_finite());
        assert_eq!(report.times.len(), 6);
    }
}
