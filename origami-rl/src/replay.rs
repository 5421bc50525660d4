//! A replay buffer preallocated in f32, overwritten oldest-first, sampled uniformly with its own
//! seeded generator so that a run's batches depend only on its seed.

use crate::sac::Batch;
use origami_core::error::{OrigamiError, Result};
use rand::RngExt;

/// Transitions in flat f32 arrays of fixed capacity.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplayBuffer {
    obs_dim: usize,
    act_dim: usize,
    capacity: usize,
    len: usize,
    pos: usize,
    obs: Vec<f32>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    next_obs: Vec<f32>,
    terminated: Vec<f32>,
    /// The expert's action for each of the first rows (`labels.len() / act_dim` of them):
    /// demonstrations (the action taken) and DAgger's relabelled states (not the action
    /// taken). Only a prefix of the buffer before it wraps, so it grows as rows are labelled.
    labels: Vec<f32>,
    /// 1 for a row the run's demonstrator acted (a jump-start roll-in step,
    /// `SacConfig::guide_bc_weight` clones it where the critics agree), else 0.
    guided: Vec<f32>,
    /// Environment steps each row spans: 1 for a one-step transition, m for an n-step row
    /// whose reward sums m discounted rewards and whose next observation is m steps on
    /// (`SacConfig::n_step`), so that its bootstrap is discounted by `gamma^m`.
    horizons: Vec<f32>,
    /// Whether the rows came from a wrapped checkpoint unrolled into a larger buffer: its
    /// first rows are then its oldest surviving ones, not the run's first.
    unrolled: bool,
}

impl ReplayBuffer {
    /// An empty buffer for `capacity` transitions, all memory allocated now.
    pub fn new(capacity: usize, obs_dim: usize, act_dim: usize) -> Result<Self> {
        if capacity == 0 || obs_dim == 0 || act_dim == 0 {
            return Err(OrigamiError::invalid(format!(
                "replay buffer of capacity {capacity} for {obs_dim}-value observations and {act_dim}-value actions: none may be 0"
            )));
        }
        Ok(Self {
            obs_dim,
            act_dim,
            capacity,
            len: 0,
            pos: 0,
            obs: vec![0.0; capacity * obs_dim],
            actions: vec![0.0; capacity * act_dim],
            rewards: vec![0.0; capacity],
            next_obs: vec![0.0; capacity * obs_dim],
            terminated: vec![0.0; capacity],
            labels: Vec::new(),
            guided: vec![0.0; capacity],
            horizons: vec![1.0; capacity],
            unrolled: false,
        })
    }

    /// Transitions stored.
    pub fn len(&self) -> usize {
        self.len
    }

    /// True when nothing is stored yet.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Maximum number of transitions.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// Stores one transition, replacing the oldest when full. `terminated` is the task's
    /// terminal flag only: truncated transitions are stored as not terminated.
    pub fn push(
        &mut self,
        obs: &[f32],
        action: &[f32],
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
    ) -> Result<()> {
        self.push_labelled(obs, action, None, reward, next_obs, terminated)
    }

    /// Marks the transition stored last as one the run's demonstrator acted (a roll-in
    /// step), so that sampled batches say so (`Batch::guided`); a row's mark is cleared when
    /// it is written over.
    pub fn mark_last_guided(&mut self) {
        if self.len > 0 {
            let last = (self.pos + self.capacity - 1) % self.capacity;
            self.guided[last] = 1.0;
        }
    }

    /// Says that the transition stored last spans `steps` environment steps (an n-step row,
    /// `SacConfig::n_step`); a row written over is one step again.
    pub fn set_last_horizon(&mut self, steps: usize) -> Result<()> {
        if steps == 0 || steps > u16::MAX as usize {
            return Err(OrigamiError::invalid(format!(
                "replay buffer: a row spans {steps} environment steps, expected 1 to {}",
                u16::MAX
            )));
        }
        if self.len > 0 {
            let last = (self.pos + self.capacity - 1) % self.capacity;
            self.horizons[last] = steps as f32;
        }
        Ok(())
    }

    /// Expert-labelled rows stored: the first rows of the buffer.
    pub fn labelled(&self) -> usize {
        self.labels.len() / self.act_dim
    }

    /// Labels the first `rows` rows with their own actions (demonstrations from a checkpoint
    /// written before labels were stored), unless the buffer has wrapped over them (before or
    /// since it was saved: a wrapped checkpoint restored into a larger buffer is unrolled, its
    /// demonstrations gone).
    pub fn label_with_actions(&mut self, rows: usize) -> Result<()> {
        if rows > self.len {
            return Err(OrigamiError::invalid(format!(
                "replay buffer: cannot label {rows} rows of {} stored",
                self.len
            )));
        }
        if self.len < self.capacity && !self.unrolled {
            self.labels = self.actions[..rows * self.act_dim].to_vec();
        }
        Ok(())
    }

    /// [`Self::push`], with the expert's action `label` for `obs` when given (the action
    /// itself for a demonstration). Labelled rows must be the first ones: a label is refused
    /// after an unlabelled row or once the buffer has wrapped.
    pub fn push_labelled(
        &mut self,
        obs: &[f32],
        action: &[f32],
        label: Option<&[f32]>,
        reward: f32,
        next_obs: &[f32],
        terminated: bool,
    ) -> Result<()> {
        if let Some(l) = label {
            if l.len() != self.act_dim || l.iter().any(|v| !v.is_finite()) {
                return Err(OrigamiError::invalid(format!(
                    "replay buffer: expert label {l:?}, expected {} finite values",
                    self.act_dim
                )));
            }
            if self.labelled() != self.len || self.len != self.pos || self.len == self.capacity {
                return Err(OrigamiError::invalid(format!(
                    "replay buffer: labels cover only the first rows, and row {} follows unlabelled ones or the buffer is full",
                    self.pos
                )));
            }
        }
        if obs.len() != self.obs_dim
            || next_obs.len() != self.obs_dim
            || action.len() != self.act_dim
        {
            return Err(OrigamiError::invalid(format!(
                "replay buffer: transition of {} / {} / {} values, expected {} / {} / {}",
                obs.len(),
                action.len(),
                next_obs.len(),
                self.obs_dim,
                self.act_dim,
                self.obs_dim
            )));
        }
        if !reward.is_finite()
            || obs
                .iter()
                .chain(action)
                .chain(next_obs)
                .any(|v| !v.is_finite())
        {
            return Err(OrigamiError::invalid(
                "replay buffer: transition with a non-finite value",
            ));
        }
        let (o, a, i) = (self.obs_dim, self.act_dim, self.pos);
        self.obs[i * o..(i + 1) * o].copy_from_slice(obs);
        self.next_obs[i * o..(i + 1) * o].copy_from_slice(next_obs);
        self.actions[i * a..(i + 1) * a].copy_from_slice(action);
        self.rewards[i] = reward;
        self.terminated[i] = if terminated { 1.0 } else { 0.0 };
        self.guided[i] = 0.0;
        self.horizons[i] = 1.0;
        if let Some(l) = label {
            self.labels.extend_from_slice(l);
        }
        self.pos = (self.pos + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        Ok(())
    }

    /// Fills `batch` with `n` transitions drawn uniformly with replacement by `rng`, reusing its
    /// allocations.
    pub fn sample_into<R: rand::Rng>(
        &self,
        n: usize,
        rng: &mut R,
        batch: &mut Batch,
    ) -> Result<()> {
        self.sample_mixed_into(n, 0, 0, rng, batch)
    }

    /// [`Self::sample_into`], with the first `from_head` rows drawn from the first `head`
    /// transitions stored (demonstrations) instead, as long as the buffer has not wrapped over
    /// them (then, and when `head` is 0, every row is uniform). Those rows also carry their
    /// expert labels in `batch.labels` (the action taken where a row has no label).
    pub fn sample_mixed_into<R: rand::Rng>(
        &self,
        n: usize,
        head: usize,
        from_head: usize,
        rng: &mut R,
        batch: &mut Batch,
    ) -> Result<()> {
        let head_intact = head > 0 && head <= self.len && self.len < self.capacity;
        let from_head = if head_intact { from_head.min(n) } else { 0 };
        batch.demo_rows = from_head;
        if self.len == 0 || n == 0 {
            return Err(OrigamiError::invalid(format!(
                "replay buffer: cannot sample {n} transitions from {} stored",
                self.len
            )));
        }
        let (o, a) = (self.obs_dim, self.act_dim);
        batch.len = n;
        for v in [
            &mut batch.obs,
            &mut batch.actions,
            &mut batch.rewards,
            &mut batch.next_obs,
            &mut batch.terminated,
            &mut batch.labels,
            &mut batch.guided,
            &mut batch.horizons,
        ] {
            v.clear();
        }
        for row in 0..n {
            let i = rng.random_range(0..if row < from_head { head } else { self.len });
            batch.obs.extend_from_slice(&self.obs[i * o..(i + 1) * o]);
            batch
                .actions
                .extend_from_slice(&self.actions[i * a..(i + 1) * a]);
            batch.rewards.push(self.rewards[i]);
            batch
                .next_obs
                .extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            batch.terminated.push(self.terminated[i]);
            batch.guided.push(self.guided[i]);
            batch.horizons.push(self.horizons[i]);
            if row < from_head {
                let src = if i < self.labelled() {
                    &self.labels
                } else {
                    &self.actions
                };
                batch.labels.extend_from_slice(&src[i * a..(i + 1) * a]);
            }
        }
        Ok(())
    }

    /// The stored arrays (first `len` rows of each, the labelled rows of `labels`) and the
    /// write position, for checkpoints.
    pub fn arrays(&self) -> [(&'static str, &[f32]); 8] {
        let (n, o, a) = (self.len, self.obs_dim, self.act_dim);
        [
            ("obs", &self.obs[..n * o]),
            ("actions", &self.actions[..n * a]),
            ("rewards", &self.rewards[..n]),
            ("next_obs", &self.next_obs[..n * o]),
            ("terminated", &self.terminated[..n]),
            ("labels", &self.labels),
            ("guided", &self.guided[..n]),
            ("horizons", &self.horizons[..n]),
        ]
    }

    /// Next slot to be written.
    pub fn position(&self) -> usize {
        self.pos
    }

    /// Rebuilds the content written by [`arrays`](Self::arrays) and [`position`](Self::position);
    /// `get` answers None for an array the checkpoint lacks (only `labels`, `guided` and
    /// `horizons` may be missing: checkpoints from before they existed, whose rows are then
    /// unlabelled, unguided and one step each).
    ///
    /// A buffer larger than the one saved takes its rows too (a run resumed with a larger
    /// `buffer_size`): a saved buffer that had wrapped (`pos != len`, so it was full at
    /// capacity `len`) is unrolled oldest first, so that the new rows follow the newest.
    /// Answers whether it did so. A refused checkpoint leaves the buffer as it was.
    pub fn restore(
        &mut self,
        len: usize,
        pos: usize,
        mut get: impl FnMut(&str) -> Result<Option<Vec<f32>>>,
    ) -> Result<bool> {
        if len > self.capacity {
            return Err(OrigamiError::invalid(format!(
                "replay buffer: the checkpoint holds {len} transitions, more than this buffer's capacity of {} (buffer_size may grow on a resume, not shrink)",
                self.capacity
            )));
        }
        if pos > len || pos >= self.capacity {
            return Err(OrigamiError::invalid(format!(
                "replay buffer: stored position {pos} lies outside its {len} transitions"
            )));
        }
        // Rows saved[pos..len] are the oldest of a wrapped buffer, saved[..pos] the newest.
        let grown = len < self.capacity && pos != len;
        let (o, a) = (self.obs_dim, self.act_dim);
        let labels = get("labels")?.unwrap_or_default();
        if labels.len() % a != 0 || labels.len() / a > len {
            return Err(OrigamiError::invalid(format!(
                "replay buffer: {} label values for {len} rows of {a}-value actions",
                labels.len()
            )));
        }
        if grown && !labels.is_empty() {
            return Err(OrigamiError::invalid(
                "replay buffer: a wrapped buffer with expert-labelled rows cannot grow (the labels cover the first rows)",
            ));
        }
        let guided = get("guided")?.unwrap_or_else(|| vec![0.0; len]);
        if guided.len() != len || guided.iter().any(|&g| g != 0.0 && g != 1.0) {
            return Err(OrigamiError::invalid(format!(
                "replay buffer: guided flags hold {} values (0 or 1), expected {len}",
                guided.len()
            )));
        }
        let horizons = get("horizons")?.unwrap_or_else(|| vec![1.0; len]);
        if horizons.len() != len
            || horizons
                .iter()
                .any(|&h| !(1.0..=f32::from(u16::MAX)).contains(&h) || h.fract() != 0.0)
        {
            return Err(OrigamiError::invalid(format!(
                "replay buffer: row horizons hold {} values (whole numbers of steps from 1), expected {len}",
                horizons.len()
            )));
        }
        // Every array is read and checked before any is copied, so a bad checkpoint leaves
        // this buffer as it was.
        type Column = fn(&mut ReplayBuffer) -> &mut Vec<f32>;
        let columns: [(&str, usize, Column); 5] = [
            ("obs", o, |b| &mut b.obs),
            ("actions", a, |b| &mut b.actions),
            ("rewards", 1, |b| &mut b.rewards),
            ("next_obs", o, |b| &mut b.next_obs),
            ("terminated", 1, |b| &mut b.terminated),
        ];
        let mut read = Vec::with_capacity(columns.len());
        for (name, width, _) in columns {
            let v = get(name)?.ok_or_else(|| {
                OrigamiError::invalid(format!("replay buffer: array {name} missing"))
            })?;
            if v.len() != len * width {
                return Err(OrigamiError::invalid(format!(
                    "replay buffer: array {name} holds {} values, expected {}",
                    v.len(),
                    len * width
                )));
            }
            read.push(v);
        }
        let unroll = |mut v: Vec<f32>, width: usize| {
            if grown {
                v.rotate_left(pos * width);
            }
            v
        };
        for ((_, width, column), v) in columns.into_iter().zip(read) {
            let n = v.len();
            column(self)[..n].copy_from_slice(&unroll(v, width));
        }
        self.labels = labels;
        self.guided[..len].copy_from_slice(&unroll(guided, 1));
        self.guided[len..].fill(0.0);
        self.horizons[..len].copy_from_slice(&unroll(horizons, 1));
        self.horizons[len..].fill(1.0);
        self.len = len;
        self.pos = if len == self.capacity { pos } else { len };
        self.unrolled = grown;
        Ok(grown)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn filled(cap: usize, n: usize) -> ReplayBuffer {
        let mut b = ReplayBuffer::new(cap, 2, 1).unwrap();
        for i in 0..n {
            let x = i as f32;
            b.push(&[x, -x], &[x / 10.0], x, &[x + 1.0, -x - 1.0], i % 3 == 0)
                .unwrap();
            b.set_last_horizon(i % 4 + 1).unwrap();
        }
        b
    }

    #[test]
    fn mixed_batches_draw_their_first_rows_from_the_head_until_it_is_overwritten() {
        let b = filled(100, 60);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        let mut batch = Batch::default();
        b.sample_mixed_into(200, 5, 100, &mut rng, &mut batch)
            .unwrap();
        let xs: Vec<f32> = (0..200).map(|r| batch.obs[2 * r]).collect();
        assert!(xs[..100].iter().all(|&x| x < 5.0), "{:?}", &xs[..100]);
        // The other half is uniform over all 60: about 11 of 100 from the head, by chance.
        let beyond = xs[100..].iter().filter(|&&x| x >= 5.0).count();
        assert!(
            (70..100).contains(&beyond),
            "{beyond} of 100 beyond the head"
        );
        assert!(xs[100..].iter().any(|&x| x >= 30.0));
        // Once the buffer is full the head may be overwritten: every row is uniform again.
        let full = filled(100, 100);
        full.sample_mixed_into(200, 5, 100, &mut rng, &mut batch)
            .unwrap();
        assert!(batch.obs.chunks(2).take(100).any(|o| o[0] >= 5.0));
        // The plain sampler is the mixed one with no head.
        let (mut r1, mut r2) = (
            rand_chacha::ChaCha8Rng::seed_from_u64(9),
            rand_chacha::ChaCha8Rng::seed_from_u64(9),
        );
        let mut other = Batch::default();
        b.sample_into(32, &mut r1, &mut batch).unwrap();
        b.sample_mixed_into(32, 0, 16, &mut r2, &mut other).unwrap();
        assert_eq!(batch.obs, other.obs);
    }

    #[test]
    fn wraps_oldest_first_and_samples_rows_intact() {
        let b = filled(4, 6);
        assert_eq!((b.len(), b.position()), (4, 2));
        // Rows 0 and 1 were overwritten by transitions 4 and 5.
        assert_eq!(&b.obs[..4], &[4.0, -4.0, 5.0, -5.0]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut batch = Batch::default();
        b.sample_into(64, &mut rng, &mut batch).unwrap();
        let mut seen = std::collections::BTreeSet::new();
        for r in 0..64 {
            let x = batch.obs[2 * r];
            assert!((2.0..=5.0).contains(&x), "stale row {x}");
            assert_eq!(batch.obs[2 * r + 1], -x);
            assert_eq!(batch.next_obs[2 * r], x + 1.0);
            assert_eq!(batch.actions[r], x / 10.0);
            assert_eq!(batch.rewards[r], x);
            let term = if (x as usize).is_multiple_of(3) {
                1.0
            } else {
                0.0
            };
            assert_eq!(batch.terminated[r], term);
            assert_eq!(batch.horizons[r], (x as usize % 4 + 1) as f32);
            seen.insert(x as i32);
        }
        assert_eq!(seen.len(), 4, "every stored row is drawn");
        // Same seed, same batch.
        let mut again = Batch::default();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        b.sample_into(64, &mut rng, &mut again).unwrap();
        assert_eq!(batch, again);
    }

    #[test]
    fn head_rows_carry_their_expert_labels_and_labels_stay_a_prefix() {
        let mut b = ReplayBuffer::new(16, 2, 1).unwrap();
        // Rows 0..6 labelled with -10 x, not the action taken (x / 10); rows 6.. unlabelled.
        for i in 0..10 {
            let x = i as f32;
            let label = [-10.0 * x];
            let label = (i < 6).then_some(&label[..]);
            b.push_labelled(&[x, -x], &[x / 10.0], label, x, &[x, x], false)
                .unwrap();
        }
        assert_eq!(b.labelled(), 6);
        assert!(
            b.push_labelled(&[0.0, 0.0], &[0.0], Some(&[1.0]), 0.0, &[0.0, 0.0], false)
                .is_err(),
            "a label after unlabelled rows"
        );
        assert_eq!(b.len(), 10, "the refused row was not stored");
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(9);
        let mut batch = Batch::default();
        b.sample_mixed_into(40, 6, 25, &mut rng, &mut batch)
            .unwrap();
        assert_eq!((batch.demo_rows, batch.labels.len()), (25, 25));
        for r in 0..25 {
            let x = batch.obs[2 * r];
            assert!(x < 6.0);
            assert_eq!(batch.labels[r], -10.0 * x);
            assert_eq!(batch.actions[r], x / 10.0);
        }
        // A head reaching past the labels falls back to the actions taken.
        b.sample_mixed_into(60, 10, 60, &mut rng, &mut batch)
            .unwrap();
        for r in 0..60 {
            let x = batch.obs[2 * r];
            let want = if x < 6.0 { -10.0 * x } else { x / 10.0 };
            assert_eq!(batch.labels[r], want);
        }
        // Labels round-trip through the checkpoint arrays; an old checkpoint has none.
        let arrays = saved(&b);
        assert_eq!(restored(&b, &arrays, None), b);
        let mut old = restored(&b, &arrays, Some("labels"));
        assert_eq!(old.labelled(), 0);
        old.label_with_actions(4).unwrap();
        assert_eq!((old.labelled(), &old.labels[..]), (4, &old.actions[..4]));
        assert!(old.label_with_actions(11).is_err());
        let mut bad = ReplayBuffer::new(16, 2, 1).unwrap();
        assert!(
            bad.restore(b.len(), b.position(), |k| Ok(match k {
                "labels" => Some(vec![0.0; 11]),
                _ => arrays.get(k).cloned(),
            }))
            .is_err(),
            "more labelled rows than rows"
        );
    }

    #[test]
    fn restore_round_trips_and_bad_input_is_refused() {
        let b = filled(8, 5);
        let arrays: std::collections::BTreeMap<&str, Vec<f32>> =
            b.arrays().iter().map(|(k, v)| (*k, v.to_vec())).collect();
        let mut c = ReplayBuffer::new(8, 2, 1).unwrap();
        let grown = c.restore(b.len(), b.position(), |k| Ok(arrays.get(k).cloned()));
        assert!(!grown.unwrap(), "same capacity: nothing to unroll");
        assert_eq!(b, c);
        assert!(c.restore(5, 6, |k| Ok(arrays.get(k).cloned())).is_err());
        assert!(
            ReplayBuffer::new(4, 2, 1)
                .unwrap()
                .restore(5, 5, |k| Ok(arrays.get(k).cloned()))
                .is_err()
        );
        assert!(
            c.restore(5, 5, |k| Ok(arrays.get(k).filter(|_| k != "obs").cloned()))
                .is_err()
        );
        // A checkpoint from before n-step rows has no horizons: one step each.
        c.restore(5, 5, |k| {
            Ok(arrays.get(k).filter(|_| k != "horizons").cloned())
        })
        .unwrap();
        assert_eq!(c.arrays()[7], ("horizons", &[1.0f32; 5][..]));
        for bad in [vec![1.0, 2.0, 0.0, 1.0, 1.0], vec![1.5; 5], vec![1.0; 4]] {
            let e = c
                .restore(5, 5, |k| {
                    Ok(if k == "horizons" {
                        Some(bad.clone())
                    } else {
                        arrays.get(k).cloned()
                    })
                })
                .unwrap_err()
                .to_string();
            assert!(e.contains("horizons"), "{e}");
        }
        // A refused checkpoint leaves the buffer as it was, even when the bad array comes
        // after arrays that were fine: here 3 rows whose last array is too short.
        let before = c.clone();
        let short = filled(8, 3);
        let short: std::collections::BTreeMap<&str, Vec<f32>> = short
            .arrays()
            .iter()
            .map(|(k, v)| (*k, v.to_vec()))
            .collect();
        let e = c
            .restore(3, 3, |k| {
                // Values unlike c's rows, so that a copy before the refusal would show.
                Ok(short.get(k).map(|v| match k {
                    "terminated" => v[..2].to_vec(),
                    "obs" | "actions" | "rewards" | "next_obs" => {
                        v.iter().map(|x| x + 100.0).collect()
                    }
                    _ => v.clone(),
                }))
            })
            .unwrap_err()
            .to_string();
        assert!(e.contains("terminated"), "{e}");
        assert_eq!(c, before);
        assert!(c.set_last_horizon(0).is_err());
        let mut d = ReplayBuffer::new(8, 2, 1).unwrap();
        assert!(
            d.push(&[f32::NAN, 0.0], &[0.0], 0.0, &[0.0, 0.0], false)
                .is_err()
        );
        assert!(d.push(&[0.0], &[0.0], 0.0, &[0.0, 0.0], false).is_err());
        assert!(d.is_empty());
        assert!(
            d.sample_into(
                4,
                &mut rand_chacha::ChaCha8Rng::seed_from_u64(0),
                &mut Batch::default()
            )
            .is_err()
        );
    }

    #[test]
    fn a_larger_buffer_takes_a_wrapped_checkpoint_oldest_first_and_goes_on_after_its_newest() {
        // Capacity 4, transitions 0..6: rows hold 4 5 2 3, position 2.
        let small = filled(4, 6);
        let arrays = saved(&small);
        let mut big = ReplayBuffer::new(10, 2, 1).unwrap();
        let grown = big.restore(small.len(), small.position(), |k| {
            Ok(arrays.get(k).cloned())
        });
        assert!(grown.unwrap(), "a wrapped buffer is unrolled");
        assert_eq!((big.len(), big.position()), (4, 4));
        // The same as a buffer of capacity 10 that was given transitions 2..6 in order.
        let mut want = ReplayBuffer::new(10, 2, 1).unwrap();
        for i in 2..6 {
            let x = i as f32;
            want.push(&[x, -x], &[x / 10.0], x, &[x + 1.0, -x - 1.0], i % 3 == 0)
                .unwrap();
            want.set_last_horizon(i % 4 + 1).unwrap();
        }
        want.unrolled = true;
        assert_eq!(big, want);
        // A checkpoint from before labels were stored: its first rows were demonstrations,
        // but they were overwritten before it was saved, so none are marked now.
        let mut legacy = big.clone();
        legacy.label_with_actions(2).unwrap();
        assert_eq!(legacy.labelled(), 0);
        // Transition 6 goes after 5, and nothing is overwritten until 10 are held.
        big.push(&[6.0, -6.0], &[0.6], 6.0, &[7.0, -7.0], true)
            .unwrap();
        assert_eq!(
            &saved(&big)["obs"][..],
            &[2.0, -2.0, 3.0, -3.0, 4.0, -4.0, 5.0, -5.0, 6.0, -6.0]
        );
        // A buffer that had not wrapped is taken as it is.
        let part = filled(8, 3);
        let a = saved(&part);
        let mut c = ReplayBuffer::new(10, 2, 1).unwrap();
        assert!(!c.restore(3, 3, |k| Ok(a.get(k).cloned())).unwrap());
        assert_eq!(saved(&c), a);
        // Labelled rows of a wrapped buffer cannot move, and nothing is written on refusal.
        let mut labelled = saved(&small);
        labelled.insert("labels", vec![0.5]);
        let mut d = ReplayBuffer::new(10, 2, 1).unwrap();
        let e = d
            .restore(small.len(), small.position(), |k| {
                Ok(labelled.get(k).cloned())
            })
            .unwrap_err();
        assert!(e.to_string().contains("labelled"), "{e}");
        assert_eq!(d, ReplayBuffer::new(10, 2, 1).unwrap());
        // Guided flags move with their rows.
        let mut g = ReplayBuffer::new(3, 1, 1).unwrap();
        for i in 0..5 {
            g.push(&[i as f32], &[0.0], 0.0, &[0.0], false).unwrap();
            if i == 3 {
                g.mark_last_guided();
            }
        }
        let ga = saved(&g);
        let mut gb = ReplayBuffer::new(6, 1, 1).unwrap();
        gb.restore(g.len(), g.position(), |k| Ok(ga.get(k).cloned()))
            .unwrap();
        let after = saved(&gb);
        assert_eq!(after["obs"], vec![2.0, 3.0, 4.0]);
        assert_eq!(after["guided"], vec![0.0, 1.0, 0.0]);
    }

    /// The checkpoint arrays of `b` by name.
    fn saved(b: &ReplayBuffer) -> std::collections::BTreeMap<&'static str, Vec<f32>> {
        b.arrays().iter().map(|(k, v)| (*k, v.to_vec())).collect()
    }

    /// A buffer shaped like `b` restored from `arrays`, as a checkpoint without `missing`.
    fn restored(
        b: &ReplayBuffer,
        arrays: &std::collections::BTreeMap<&str, Vec<f32>>,
        missing: Option<&str>,
    ) -> ReplayBuffer {
        let mut c = ReplayBuffer::new(b.capacity(), b.obs_dim, b.act_dim).unwrap();
        c.restore(b.len(), b.position(), |k| {
            Ok(arrays.get(k).filter(|_| Some(k) != missing).cloned())
        })
        .unwrap();
        c
    }

    #[test]
    fn guided_flags_follow_their_rows_through_sampling_wrapping_and_checkpoints() {
        // Capacity 8: rows x = 0..12, the demonstrator's where x % 3 == 0; the last 8 stay.
        let mut b = ReplayBuffer::new(8, 1, 1).unwrap();
        for i in 0..12 {
            let x = i as f32;
            b.push(&[x], &[0.5], 0.0, &[x], false).unwrap();
            if i % 3 == 0 {
                b.mark_last_guided();
            }
        }
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let mut batch = Batch::default();
        b.sample_into(200, &mut rng, &mut batch).unwrap();
        assert_eq!(batch.guided.len(), 200);
        for (o, g) in batch.obs.iter().zip(&batch.guided) {
            assert!(*o >= 4.0, "overwritten row {o} sampled");
            assert_eq!(*g == 1.0, (*o as usize).is_multiple_of(3), "row {o}");
        }
        // Plain rows 12..16 replace 4..8, the guided 6 among them: of the guided rows only 9
        // is left.
        for i in 12..16 {
            let x = i as f32;
            b.push(&[x], &[0.5], 0.0, &[x], false).unwrap();
        }
        let arrays = saved(&b);
        let by_row: Vec<(f32, f32)> = arrays["obs"]
            .iter()
            .copied()
            .zip(arrays["guided"].iter().copied())
            .collect();
        for (o, g) in &by_row {
            assert_eq!(*g == 1.0, *o == 9.0, "row {o}");
        }
        assert_eq!(restored(&b, &arrays, None), b);
        // A checkpoint from before the flags: nothing guided.
        let old = restored(&b, &arrays, Some("guided"));
        assert!(old.arrays()[6].1.iter().all(|&g| g == 0.0));
        let mut bad = ReplayBuffer::new(8, 1, 1).unwrap();
        let e = bad
            .restore(b.len(), b.position(), |k| {
                Ok(match k {
                    "guided" => Some(vec![0.5; 8]),
                    _ => arrays.get(k).cloned(),
                })
            })
            .unwrap_err();
        assert!(e.to_string().contains("guided"), "{e}");
    }
}
