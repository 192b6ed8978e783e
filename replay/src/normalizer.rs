//! Running mean/std normaliser of baselines' HER: sums and squared sums in f64 over everything
//! seen, std = √max(eps², E[x²] − E[x]²), outputs clipped to ±clip_range.

use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Normalizer {
    eps: f64,
    clip_range: f32,
    sum: Vec<f64>,
    sumsq: Vec<f64>,
    count: f64,
    /// Statistics as of the last `recompute` (what normalisation uses).
    mean: Vec<f32>,
    std: Vec<f32>,
}

impl Normalizer {
    /// `eps` 0.01 and `clip_range` 5 in baselines.
    pub fn new(size: usize, eps: f64, clip_range: f32) -> Self {
        Normalizer {
            eps,
            clip_range,
            sum: vec![0.0; size],
            sumsq: vec![0.0; size],
            count: 0.0,
            mean: vec![0.0; size],
            std: vec![1.0; size],
        }
    }

    pub fn size(&self) -> usize {
        self.sum.len()
    }
    pub fn count(&self) -> f64 {
        self.count
    }
    pub fn mean(&self) -> &[f32] {
        &self.mean
    }
    pub fn std(&self) -> &[f32] {
        &self.std
    }

    /// Adds `rows` (`n × size`) to the running sums (stats change only at `recompute`).
    pub fn update(&mut self, rows: &[f32]) {
        let size = self.size();
        assert_eq!(rows.len() % size, 0, "rows must be n × size");
        for row in rows.chunks_exact(size) {
            for ((s, q), &x) in self.sum.iter_mut().zip(&mut self.sumsq).zip(row) {
                let x = f64::from(x);
                *s += x;
                *q += x * x;
            }
        }
        self.count += (rows.len() / size) as f64;
    }

    /// Recomputes mean and std from the sums.
    pub fn recompute(&mut self) {
        if self.count == 0.0 {
            return;
        }
        for i in 0..self.size() {
            let mean = self.sum[i] / self.count;
            let var = (self.sumsq[i] / self.count - mean * mean).max(self.eps * self.eps);
            self.mean[i] = mean as f32;
            self.std[i] = var.sqrt() as f32;
        }
    }

    /// `out = clip((x − mean)/std, ±clip_range)` for `x` of length `size`.
    #[inline]
    pub fn normalize(&self, x: &[f32], out: &mut [f32]) {
        let c = self.clip_range;
        for (((o, &x), &m), &s) in out.iter_mut().zip(x).zip(&self.mean).zip(&self.std) {
            *o = ((x - m) / s).clamp(-c, c);
        }
    }

    /// `normalize(clip(x, ±pre_clip))`: baselines clips raw observations and goals first.
    #[inline]
    pub fn normalize_clipped(&self, x: &[f32], pre_clip: f32, out: &mut [f32]) {
        let c = self.clip_range;
        for (((o, &x), &m), &s) in out.iter_mut().zip(x).zip(&self.mean).zip(&self.std) {
            *o = ((x.clamp(-pre_clip, pre_clip) - m) / s).clamp(-c, c);
        }
    }

    /// The raw statistics for checkpoints and weight broadcasts: (sum, sumsq, count).
    pub fn sums(&self) -> (&[f64], &[f64], f64) {
        (&self.sum, &self.sumsq, self.count)
    }

    /// Restores the raw statistics and recomputes mean/std.
    pub fn set_sums(&mut self, sum: &[f64], sumsq: &[f64], count: f64) {
        self.sum.copy_from_slice(sum);
        self.sumsq.copy_from_slice(sumsq);
        self.count = count;
        self.recompute();
    }

    /// Sets mean and std directly (actors receive these with the weights).
    pub fn set_stats(&mut self, mean: &[f32], std: &[f32]) {
        self.mean.copy_from_slice(mean);
        self.std.copy_from_slice(std);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_a_two_pass_reference() {
        let data: Vec<f32> = (0..300)
            .map(|i| ((i * 37 % 101) as f32 * 0.13).sin() * 3.0 + (i % 3) as f32)
            .collect();
        let mut n = Normalizer::new(3, 0.01, 5.0);
        // Feed in uneven chunks; the result must not depend on chunking.
        n.update(&data[..30]);
        n.update(&data[30..210]);
        n.update(&data[210..]);
        n.recompute();
        for k in 0..3 {
            let col: Vec<f64> = data.iter().skip(k).step_by(3).map(|&x| x as f64).collect();
            let mean = col.iter().sum::<f64>() / col.len() as f64;
            let var = col.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / col.len() as f64;
            assert!((n.mean()[k] as f64 - mean).abs() < 1e-6, "mean {k}");
            assert!((n.std()[k] as f64 - var.sqrt()).abs() < 1e-5, "std {k}");
        }
    }

    #[test]
    fn std_floor_and_clipping() {
        let mut n = Normalizer::new(1, 0.01, 5.0);
        n.update(&[2.0; 10]);
        n.recompute();
        assert_eq!(n.std()[0], 0.01, "constant input: std floored at eps");
        let mut out = [0.0];
        n.normalize(&[3.0], &mut out);
        assert_eq!(out[0], 5.0, "(3 − 2)/0.01 = 100, clipped to 5");
        n.normalize(&[2.02], &mut out);
        assert!((out[0] - 2.0).abs() < 1e-3);
    }
}
