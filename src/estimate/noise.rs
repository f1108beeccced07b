//! The estimator's own measure of how well its model fits the frames.
//!
//! `estimator.pixel_sigma_px` is what the user believes of the sensor; the frames say
//! otherwise when the noise is larger or when calibration, LED placement and the sensor's
//! sub-pixel bias leave systematic residuals. `NoiseScale` tracks the median χ² of
//! four-spot fits and scales the assumed pixel σ until that median is what a correct σ
//! would give. A median, not a mean: reflections and glitches (gross errors, rejected by
//! the gate) do not move it as long as they are fewer than half of the frames, so the gate
//! widens for noise and model error but keeps rejecting spots that are not LEDs.

/// Step of the log-scale per frame (≈ 0.3 s to track a factor of 2 at 250 Hz).
const STEP: f64 = 0.03;
/// Range of the variance factor: a quarter of the configured σ² to 100² times it.
const MIN_FACTOR2: f64 = 0.25;
const MAX_FACTOR2: f64 = 1.0e4;

/// Online scale of the pixel noise, relative to the configured σ.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NoiseScale {
    log_factor2: f64,
}

impl Default for NoiseScale {
    fn default() -> Self {
        NoiseScale { log_factor2: 0.0 }
    }
}

/// Median of χ² with `dof` degrees of freedom (Wilson–Hilferty).
fn chi2_median(dof: f64) -> f64 {
    dof * (1.0 - 2.0 / (9.0 * dof)).powi(3)
}

impl NoiseScale {
    /// The factor on the configured pixel σ that the frames support.
    pub fn factor(&self) -> f64 {
        (0.5 * self.log_factor2).exp()
    }

    /// One frame's result: its fit's χ² if it had one (a pose, or a fit rejected by the
    /// gate); frames without a fit say nothing about the noise.
    pub fn observe_result(&mut self, result: &Result<super::Estimate, super::EstimateError>) {
        match result {
            Ok(e) => self.observe(e.chi2, e.chi2_dof),
            Err(super::EstimateError::Outlier { chi2, dof }) => self.observe(*chi2, *dof),
            Err(_) => {}
        }
    }

    /// One fit's χ², computed at the current factor, with `dof` degrees of freedom
    /// (residuals − pose parameters). Non-finite values are ignored.
    pub fn observe(&mut self, chi2: f64, dof: u32) {
        if !chi2.is_finite() || dof == 0 {
            return;
        }
        let step = if chi2 > chi2_median(dof as f64) { STEP } else { -STEP };
        self.log_factor2 = (self.log_factor2 + step).clamp(MIN_FACTOR2.ln(), MAX_FACTOR2.ln());
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{ChiSquared, Distribution};

    /// χ² of a fit whose true σ is `ratio` times the assumed one, seen at `factor`.
    fn run(ratio: f64, outliers: f64, frames: usize) -> f64 {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let chi = ChiSquared::new(4.0).unwrap();
        let mut s = NoiseScale::default();
        for i in 0..frames {
            let f = s.factor();
            let gross = (i as f64 * outliers).fract() + outliers >= 1.0;
            let chi2 = if gross { 1.0e4 } else { chi.sample(&mut rng) * (ratio / f).powi(2) };
            s.observe(chi2, 4);
        }
        s.factor()
    }

    #[test]
    fn finds_a_larger_noise_within_ten_percent() {
        for ratio in [1.0, 3.0, 6.0] {
            let f = run(ratio, 0.0, 2000);
            assert!((f / ratio - 1.0).abs() < 0.1, "ratio {ratio}: factor {f}");
        }
    }

    #[test]
    fn gross_errors_in_a_fifth_of_the_frames_barely_move_it() {
        let f = run(2.0, 0.2, 3000);
        assert!((f / 2.0 - 1.0).abs() < 0.25, "{f}");
    }

    #[test]
    fn stays_within_its_bounds() {
        let mut s = NoiseScale::default();
        for _ in 0..10_000 {
            s.observe(f64::MAX, 4);
        }
        assert!((s.factor() - 100.0).abs() < 1e-6);
        s.observe(f64::NAN, 4);
        assert!((s.factor() - 100.0).abs() < 1e-6);
        for _ in 0..10_000 {
            s.observe(0.0, 4);
        }
        assert!((s.factor() - 0.5).abs() < 1e-6);
    }
}
