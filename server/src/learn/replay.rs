//! A preallocated f32 replay ring.
//!
//! All storage is allocated once at job start, so memory use is known up front
//! and nothing allocates on the hot path except the sampled batch itself.

use rand::Rng;
use tch::Tensor;

pub struct ReplayRing {
    capacity: usize,
    obs_dim: usize,
    act_dim: usize,
    obs: Vec<f32>,
    next_obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<f32>,
    /// Next row to write.
    head: usize,
    len: usize,
}

/// Transitions borrowed from a decoded batch, row-major.
pub struct Rows<'a> {
    pub obs: &'a [f32],
    pub actions: &'a [f32],
    pub rewards: &'a [f32],
    pub next_obs: &'a [f32],
    pub terminated: &'a [f32],
}

/// A sampled minibatch as `[batch, …]` tensors.
pub struct Sample {
    pub obs: Tensor,
    pub actions: Tensor,
    pub rewards: Tensor,
    pub next_obs: Tensor,
    pub terminated: Tensor,
}

impl Sample {
    /// The same minibatch on `device` (the ring lives in host memory; the learner may not).
    pub fn to_device(&self, device: tch::Device) -> Sample {
        Sample {
            obs: self.obs.to_device(device),
            actions: self.actions.to_device(device),
            rewards: self.rewards.to_device(device),
            next_obs: self.next_obs.to_device(device),
            terminated: self.terminated.to_device(device),
        }
    }
}

impl ReplayRing {
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Self {
        assert!(capacity > 0, "replay capacity must be positive");
        Self {
            capacity,
            obs_dim,
            act_dim,
            obs: vec![0.0; capacity * obs_dim],
            next_obs: vec![0.0; capacity * obs_dim],
            actions: vec![0.0; capacity * act_dim],
            rewards: vec![0.0; capacity],
            terminated: vec![0.0; capacity],
            head: 0,
            len: 0,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    pub fn act_dim(&self) -> usize {
        self.act_dim
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Appends rows, overwriting the oldest once full. The caller has checked the widths.
    pub fn push(&mut self, rows: &Rows) {
        for i in 0..rows.rewards.len() {
            let h = self.head;
            let (o, a) = (self.obs_dim, self.act_dim);
            self.obs[h * o..(h + 1) * o].copy_from_slice(&rows.obs[i * o..(i + 1) * o]);
            self.next_obs[h * o..(h + 1) * o].copy_from_slice(&rows.next_obs[i * o..(i + 1) * o]);
            self.actions[h * a..(h + 1) * a].copy_from_slice(&rows.actions[i * a..(i + 1) * a]);
            self.rewards[h] = rows.rewards[i];
            self.terminated[h] = rows.terminated[i];
            self.head = (h + 1) % self.capacity;
            self.len = (self.len + 1).min(self.capacity);
        }
    }

    /// Row indices of a uniform sample with replacement.
    pub fn sample_indices(&self, batch: usize, rng: &mut impl Rng) -> Vec<usize> {
        (0..batch).map(|_| rng.random_range(0..self.len)).collect()
    }

    pub fn gather(&self, idx: &[usize]) -> Sample {
        let n = idx.len() as i64;
        let rows = |src: &[f32], width: usize| {
            let mut out = Vec::with_capacity(idx.len() * width);
            for &i in idx {
                out.extend_from_slice(&src[i * width..(i + 1) * width]);
            }
            Tensor::from_slice(&out).view([n, width as i64])
        };
        Sample {
            obs: rows(&self.obs, self.obs_dim),
            actions: rows(&self.actions, self.act_dim),
            rewards: rows(&self.rewards, 1).view([n]),
            next_obs: rows(&self.next_obs, self.obs_dim),
            terminated: rows(&self.terminated, 1).view([n]),
        }
    }

    pub fn sample(&self, batch: usize, rng: &mut impl Rng) -> Sample {
        self.gather(&self.sample_indices(batch, rng))
    }

    /// The newest `max_rows` rows, oldest first (what a resumed learner pushes back).
    pub fn newest(&self, max_rows: usize) -> Sample {
        let n = self.len.min(max_rows);
        let start = (self.head + self.capacity - n) % self.capacity;
        let idx: Vec<usize> = (0..n).map(|k| (start + k) % self.capacity).collect();
        self.gather(&idx)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn push_one(ring: &mut ReplayRing, v: f32) {
        ring.push(&Rows { obs: &[v, v], actions: &[-v], rewards: &[v], next_obs: &[v + 0.5, v + 0.5], terminated: &[0.0] });
    }

    #[test]
    fn wraps_around_and_overwrites_the_oldest_rows() {
        let mut ring = ReplayRing::new(3, 2, 1);
        for v in 0..5 {
            push_one(&mut ring, v as f32);
        }
        // Rows 0 and 1 were overwritten by 3 and 4: slots hold [3, 4, 2].
        assert_eq!(ring.len(), 3);
        let s = ring.gather(&[0, 1, 2]);
        assert_eq!(Vec::<f32>::try_from(&s.rewards).unwrap(), [3.0, 4.0, 2.0]);
        assert_eq!(Vec::<f32>::try_from(s.obs.flatten(0, -1)).unwrap(), [3.0, 3.0, 4.0, 4.0, 2.0, 2.0]);
        assert_eq!(Vec::<f32>::try_from(s.next_obs.get(1)).unwrap(), [4.5, 4.5]);
        assert_eq!(Vec::<f32>::try_from(s.actions.flatten(0, -1)).unwrap(), [-3.0, -4.0, -2.0]);
    }

    #[test]
    fn newest_rows_come_back_oldest_first_across_the_wrap() {
        let mut ring = ReplayRing::new(3, 2, 1);
        for v in 0..5 {
            push_one(&mut ring, v as f32);
        }
        assert_eq!(Vec::<f32>::try_from(&ring.newest(2).rewards).unwrap(), [3.0, 4.0]);
        assert_eq!(Vec::<f32>::try_from(&ring.newest(10).rewards).unwrap(), [2.0, 3.0, 4.0]);
        assert_eq!(Vec::<f32>::try_from(ring.newest(10).next_obs.flatten(0, -1)).unwrap(), [2.5, 2.5, 3.5, 3.5, 4.5, 4.5]);
    }

    #[test]
    fn samples_only_filled_rows() {
        let mut ring = ReplayRing::new(100, 2, 1);
        push_one(&mut ring, 7.0);
        push_one(&mut ring, 8.0);
        let mut rng = <rand::rngs::StdRng as rand::SeedableRng>::seed_from_u64(0);
        let idx = ring.sample_indices(50, &mut rng);
        assert!(idx.iter().all(|&i| i < 2));
    }
}
