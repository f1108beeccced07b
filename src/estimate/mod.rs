//! Pose estimation: from up to four unordered IR spots to the camera's position in the
//! pattern frame and the UAV's yaw.
//!
//! Two methods share identification and the validity decision:
//! - [`Method::Paper`]: the original closed form ([`paper`]);
//! - [`Method::Refined`] (default): exact bearings from the calibrated camera, P3P on
//!   L, R, F with T choosing the branch ([`p3p`]), then Gauss–Newton on all four
//!   reprojection errors with the IMU/servo gravity direction as an optional prior
//!   ([`refine`]).
//!
//! Everything here is pure and allocation-free per frame.

pub mod geometry;
pub mod height_rate;
pub mod identify;
pub mod motion;
pub mod noise;
pub mod p3p;
pub mod paper;
pub mod refine;

use nalgebra::{Vector2, Vector3};
use serde::{Deserialize, Serialize};

use geometry::{body_yaw_from_camera, camera_down_vector, CameraModel, Led};
use identify::{collect, identify, Identified, IdentifyError, Spot};
use p3p::PoseCandidate;
use refine::Problem;

/// Which estimator runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Method {
    Paper,
    #[default]
    Refined,
}

impl Method {
    pub fn name(self) -> &'static str {
        match self {
            Method::Paper => "paper",
            Method::Refined => "refined",
        }
    }
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Method {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "paper" => Ok(Method::Paper),
            "refined" => Ok(Method::Refined),
            _ => Err(format!("{s:?} is not an estimator: paper or refined")),
        }
    }
}

/// Estimator settings (config section `[estimator]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    pub method: Method,
    pub camera: CameraModel,
    /// The camera's optical centre sits this far ahead of the pan/tilt axes (along its
    /// view); estimates are of the axes' intersection, the body's reference point.
    pub camera_ahead_of_axes_m: f64,
    /// Pixel noise of the sensor before its integer rounding, 1σ.
    pub pixel_sigma_px: f64,
    /// 1σ of the gravity direction from IMU and servos.
    pub prior_sigma_deg: f64,
    /// Largest accepted χ² of the reprojection (and prior) residuals.
    pub max_chi2: f64,
    /// Frames scoring below this paper confidence are rejected.
    pub min_confidence: f64,
    pub min_distance_m: f64,
    pub max_distance_m: f64,
    pub max_iterations: usize,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            method: Method::Refined,
            camera: CameraModel::default(),
            camera_ahead_of_axes_m: 0.025,
            pixel_sigma_px: 0.5,
            prior_sigma_deg: 2.0,
            max_chi2: 25.0,
            min_confidence: 50.0,
            min_distance_m: 0.10,
            max_distance_m: 3.0,
            max_iterations: 6,
        }
    }
}

/// One frame's input: the sensor's slots (already in image convention) and, when known,
/// the servo angles and the UAV's roll and pitch.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Observation {
    pub spots: [Option<Spot>; 4],
    pub pan_rad: f64,
    pub tilt_rad: f64,
    /// IMU roll and pitch (aerospace convention), radians.
    pub attitude_rad: Option<(f64, f64)>,
    /// Where the tracking filter expects the camera (pattern frame) at this frame. With
    /// one LED hidden, only the three-spot poses that continue this track are taken, so
    /// that the spots fitting more than one pose does not lose the frame.
    pub predicted_position_m: Option<Vector3<f64>>,
}

impl Observation {
    /// The sensor's four slots as spots, with nothing else known.
    pub fn from_slots(slots: [Option<irland_hal::camera::Blob>; 4]) -> Self {
        Observation { spots: slots.map(|s| s.map(Spot::from)), ..Observation::default() }
    }
}

/// A pose estimate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Camera position in the pattern frame, metres.
    pub position_m: Vector3<f64>,
    /// UAV yaw, counter-clockwise from facing the pattern along −x, radians.
    pub yaw_rad: f64,
    /// Per-axis 1σ of the position, metres.
    pub position_std_m: Vector3<f64>,
    /// RMS reprojection residual, pixels.
    pub residual_px: f64,
    /// χ² of the fit at the pixel σ it was made with, and its degrees of freedom
    /// (NaN and 0 for the paper's closed form).
    pub chi2: f64,
    pub chi2_dof: u32,
    /// The paper's confidence value (100 = perfect).
    pub confidence: f64,
    /// Number of spots used.
    pub spots_used: usize,
}

/// Why a frame gave no valid pose.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum EstimateError {
    #[error("{0} spots visible")]
    TooFewSpots(usize),
    #[error("identification failed: {0}")]
    Identify(#[from] IdentifyError),
    #[error("paper method: {0}")]
    Paper(#[from] paper::PaperError),
    #[error("no pose fits the spots")]
    NoSolution,
    #[error("residuals too large (χ² = {chi2:.1}): a spot is not where an LED could be")]
    Outlier { chi2: f64, dof: u32 },
    #[error("confidence {0:.0} below the threshold")]
    LowConfidence(f64),
    #[error("distance {0:.2} m outside the operating range")]
    OutOfRange(f64),
    #[error("estimate is behind the pattern")]
    BehindPattern,
    #[error("three spots fit more than one pose")]
    Ambiguous,
    #[error("no three-spot pose continues the track")]
    OffTrack,
    #[error("three-spot pose too uncertain (σ = {std_m:.3} m)")]
    Uncertain { std_m: f64 },
}

/// Three-spot fits that pass the gate must agree within this share of the distance.
const THREE_SPOT_AGREEMENT: f64 = 0.05;
/// A three-spot fit continues the track when it lies within this share of the distance
/// of the predicted position: a fresh track's few centimetres and the fit's own error
/// fit inside it, the other LED assignments and mirror poses lie farther off.
const THREE_SPOT_TRACK_GATE: f64 = 0.1;
/// A three-spot pose is used only when its 1σ position error is below this share of the
/// distance (so that 3σ stays within 10 %)…
const THREE_SPOT_MAX_STD: f64 = 0.033;
/// …or twice that while it continues a track: the track gate already keeps it within
/// 10 % of the prediction, and a pose with a wider σ still holds the motion filter to
/// the pattern while an LED is hidden, where a refused one leaves the UAV blind.
const THREE_SPOT_MAX_STD_ON_TRACK: f64 = 2.0 * THREE_SPOT_MAX_STD;
/// …but only from this far out. Closer, in the approach and the landing, poses beyond
/// the narrow limit were measured off by twice their σ (a fit with no spare spot cannot
/// show a model error), and the filter followed them into a lurch
/// (simulation-findings.md, "The chain, frame by frame").
const THREE_SPOT_ON_TRACK_MIN_DISTANCE_M: f64 = 0.9;

/// The estimator: configuration plus nothing else — each frame is independent (the
/// caller keeps a [`noise::NoiseScale`] and passes its factor in).
#[derive(Debug, Clone, Copy)]
pub struct Estimator {
    cfg: EstimatorConfig,
    /// σ of one normalised coordinate including the sensor's integer rounding.
    sigma_norm: f64,
    rho: f64,
}

const WORLD: [Led; 4] = [Led::L, Led::R, Led::T, Led::F];

impl Estimator {
    pub fn new(cfg: EstimatorConfig) -> Self {
        let sigma_px = (cfg.pixel_sigma_px.powi(2) + 1.0 / 12.0).sqrt();
        Estimator { sigma_norm: sigma_px / cfg.camera.focal_px, rho: 1.0 / cfg.camera.focal_px, cfg }
    }

    pub fn config(&self) -> &EstimatorConfig {
        &self.cfg
    }

    /// Estimates the pose from one frame, assuming the configured pixel σ.
    pub fn estimate(&self, obs: &Observation) -> Result<Estimate, EstimateError> {
        self.estimate_with_noise(obs, 1.0)
    }

    /// Estimates the pose with the pixel σ scaled by `noise_factor` (the gate and the
    /// reported uncertainty follow it).
    pub fn estimate_with_noise(&self, obs: &Observation, noise_factor: f64) -> Result<Estimate, EstimateError> {
        let scaled = Estimator { sigma_norm: self.sigma_norm * noise_factor, ..*self };
        scaled.estimate_at_sigma(obs)
    }

    fn estimate_at_sigma(&self, obs: &Observation) -> Result<Estimate, EstimateError> {
        let (pts, n) = collect(&obs.spots);
        let est = match (self.cfg.method, n) {
            (Method::Paper, 4) => self.paper(&pts, obs)?,
            (Method::Refined, 4) => self.refined_four(&pts, obs)?,
            (Method::Refined, 3) if obs.attitude_rad.is_some() => self.refined_three(&pts, obs)?,
            (_, n) => return Err(EstimateError::TooFewSpots(n)),
        };
        let mut est = est;
        // The pan/tilt keeps the pattern near the image centre, so the view points from
        // the camera to the pattern: the axes are that much farther away.
        let d = est.position_m.norm();
        if d > 0.0 {
            est.position_m *= 1.0 + self.cfg.camera_ahead_of_axes_m / d;
        }
        self.check_range(&est)?;
        Ok(est)
    }

    fn check_range(&self, est: &Estimate) -> Result<(), EstimateError> {
        let d = est.position_m.norm();
        if !d.is_finite() || d < self.cfg.min_distance_m || d > self.cfg.max_distance_m {
            return Err(EstimateError::OutOfRange(d));
        }
        if est.position_m.x <= 0.0 {
            return Err(EstimateError::BehindPattern);
        }
        if est.confidence < self.cfg.min_confidence {
            return Err(EstimateError::LowConfidence(est.confidence));
        }
        Ok(())
    }

    fn paper(&self, pts: &[Vector2<f64>; 4], obs: &Observation) -> Result<Estimate, EstimateError> {
        let id = identify(pts)?;
        let angles = paper::image_angles(&id, self.rho);
        let p = paper::position(&angles)?;
        Ok(Estimate {
            position_m: p,
            yaw_rad: geometry::wrap_angle(paper::yaw(&p, &id, self.cfg.camera.principal_u_px, self.rho, obs.pan_rad)),
            // The paper gives no uncertainty; report its own ~5 % figure per axis.
            position_std_m: Vector3::repeat(0.05 * p.norm()),
            residual_px: f64::NAN,
            chi2: f64::NAN,
            chi2_dof: 0,
            confidence: paper::confidence(&p, &id, self.rho),
            spots_used: 4,
        })
    }

    fn down_prior(&self, obs: &Observation) -> Option<(Vector3<f64>, f64)> {
        obs.attitude_rad.map(|(roll, pitch)| {
            (camera_down_vector(roll, pitch, obs.pan_rad, obs.tilt_rad), self.cfg.prior_sigma_deg.to_radians())
        })
    }

    /// Four spots: identification, P3P on L, R, F with T picking the branch, refinement.
    /// If the paper's assignment does not fit, T and F swapped is tried (a camera below
    /// the LED plane sees F above the L–R line).
    fn refined_four(&self, pts: &[Vector2<f64>; 4], obs: &Observation) -> Result<Estimate, EstimateError> {
        let id = identify(pts)?;
        let prior = self.down_prior(obs);
        let first = self.fit_four(&id, prior);
        let best = match first {
            Some((pose, chi2)) if chi2 <= self.cfg.max_chi2 => Some((pose, chi2, id)),
            _ => {
                let swapped = Identified { t: id.f, f: id.t, ..id };
                let second = self.fit_four(&swapped, prior).map(|(p, c)| (p, c, swapped));
                match (first.map(|(p, c)| (p, c, id)), second) {
                    (Some(a), Some(b)) => Some(if a.1 <= b.1 { a } else { b }),
                    (a, b) => a.or(b),
                }
            }
        };
        let (refined, chi2, id) = best.ok_or(EstimateError::NoSolution)?;
        if chi2 > self.cfg.max_chi2 {
            return Err(EstimateError::Outlier { chi2, dof: fit_dof(4, prior.is_some()) });
        }
        Ok(self.finish(&refined, &id, obs, 4, prior.is_some()))
    }

    fn normalized(&self, id: &Identified) -> [Vector2<f64>; 4] {
        let cam = &self.cfg.camera;
        [id.l, id.r, id.t, id.f].map(|p| cam.normalize(p.x, p.y))
    }

    fn fit_four(&self, id: &Identified, prior: Option<(Vector3<f64>, f64)>) -> Option<(refine::Refined, f64)> {
        let image = self.normalized(id);
        let world = WORLD.map(Led::position_m);
        let bearing = |m: &Vector2<f64>| Vector3::new(m.x, m.y, 1.0).normalize();
        // Solve with L, R, F (the best-conditioned triple); T ranks the branches.
        let candidates =
            p3p::solve(&[bearing(&image[0]), bearing(&image[1]), bearing(&image[3])], &[world[0], world[1], world[3]]);
        // The branches fit L, R, F exactly, so T's reprojection (and the prior) ranks them.
        let t_only =
            Problem { world: &world[2..3], image: &image[2..3], sigma_norm: self.sigma_norm, down_prior: prior };
        let start = candidates
            .as_slice()
            .iter()
            .map(|c| (refine::cost(&t_only, c), *c))
            .filter(|(c, _)| c.is_finite())
            .min_by(|a, b| a.0.total_cmp(&b.0))?
            .1;
        let problem = Problem { world: &world, image: &image, sigma_norm: self.sigma_norm, down_prior: prior };
        let r = refine::refine(&problem, start, self.cfg.max_iterations)?;
        Some((r, r.chi2))
    }

    /// Three spots with the IMU prior: every choice of the missing LED is tried; the
    /// assignment of the remaining three follows the paper's rule.
    fn refined_three(&self, pts: &[Vector2<f64>; 4], obs: &Observation) -> Result<Estimate, EstimateError> {
        let prior = self.down_prior(obs);
        let mut s = [pts[0], pts[1], pts[2]];
        if s.iter().any(|p| !p.x.is_finite() || !p.y.is_finite()) {
            return Err(IdentifyError::NonFinite.into());
        }
        s.sort_unstable_by(|a, b| a.x.total_cmp(&b.x));
        let (left, mid, right) = (s[0], s[1], s[2]);
        let (upper, lower) = if mid.y <= right.y { (mid, right) } else { (right, mid) };
        let (upper_l, lower_l) = if left.y <= mid.y { (left, mid) } else { (mid, left) };
        let hypotheses: [([Led; 3], [Vector2<f64>; 3]); 4] = [
            ([Led::L, Led::F, Led::R], [left, mid, right]),
            ([Led::L, Led::T, Led::R], [left, mid, right]),
            ([Led::L, Led::T, Led::F], [left, upper, lower]),
            ([Led::R, Led::T, Led::F], [right, upper_l, lower_l]),
        ];
        // Every hypothesis and every P3P branch is refined; all fits that pass the gate
        // (and continue the track, when there is one) must agree, otherwise the frame is
        // ambiguous.
        let track = obs.predicted_position_m;
        let continues = |c: &Vector3<f64>| track.is_none_or(|p| (c - p).norm() <= THREE_SPOT_TRACK_GATE * p.norm());
        let mut best: Option<(refine::Refined, [Led; 3], [Vector2<f64>; 3])> = None;
        let mut passing = [Vector3::zeros(); 16];
        let mut n_passing = 0;
        for (leds, px) in hypotheses {
            let cam = &self.cfg.camera;
            let image = px.map(|p| cam.normalize(p.x, p.y));
            let world = leds.map(Led::position_m);
            let bearings = image.map(|m| Vector3::new(m.x, m.y, 1.0).normalize());
            let problem = Problem { world: &world, image: &image, sigma_norm: self.sigma_norm, down_prior: prior };
            for start in p3p::solve(&bearings, &world).as_slice().iter().filter(|p| p.centre.x > 0.0) {
                let Some(r) = refine::refine(&problem, *start, self.cfg.max_iterations) else { continue };
                if !continues(&r.pose.centre) {
                    continue;
                }
                if r.chi2 <= self.cfg.max_chi2 && n_passing < passing.len() {
                    passing[n_passing] = r.pose.centre;
                    n_passing += 1;
                }
                if best.as_ref().is_none_or(|b| r.chi2 < b.0.chi2) {
                    best = Some((r, leds, px));
                }
            }
        }
        let (r, leds, px) =
            best.ok_or(if track.is_some() { EstimateError::OffTrack } else { EstimateError::NoSolution })?;
        if r.chi2 > self.cfg.max_chi2 {
            return Err(EstimateError::Outlier { chi2: r.chi2, dof: fit_dof(3, prior.is_some()) });
        }
        let d = r.pose.centre.norm();
        if passing[..n_passing].iter().any(|c| (c - r.pose.centre).norm() > THREE_SPOT_AGREEMENT * d) {
            return Err(EstimateError::Ambiguous);
        }
        let std = r.position_variance_m2.map(f64::sqrt);
        let wide = track.is_some() && d >= THREE_SPOT_ON_TRACK_MIN_DISTANCE_M;
        let max_std = if wide { THREE_SPOT_MAX_STD_ON_TRACK } else { THREE_SPOT_MAX_STD };
        if std.norm() > max_std * d {
            return Err(EstimateError::Uncertain { std_m: std.norm() });
        }
        // Confidence needs all four; the missing spot is predicted from the pose.
        let mut full = [Vector2::zeros(); 4];
        for (i, led) in WORLD.iter().enumerate() {
            full[i] = match leds.iter().position(|l| l == led) {
                Some(k) => px[k],
                None => {
                    self.cfg.camera.project(&(r.pose.rotation * (led.position_m() - r.pose.centre))).unwrap_or(px[0])
                }
            };
        }
        let id = Identified { l: full[0], r: full[1], t: full[2], f: full[3] };
        Ok(self.finish(&r, &id, obs, 3, prior.is_some()))
    }

    fn finish(&self, r: &refine::Refined, id: &Identified, obs: &Observation, used: usize, prior: bool) -> Estimate {
        let pose: &PoseCandidate = &r.pose;
        let residual_dims = (2 * used) as f64;
        Estimate {
            position_m: pose.centre,
            yaw_rad: body_yaw_from_camera(&pose.rotation, obs.pan_rad, obs.tilt_rad),
            position_std_m: r.position_variance_m2.map(f64::sqrt),
            residual_px: (r.chi2 / residual_dims).sqrt() * self.sigma_norm * self.cfg.camera.focal_px,
            chi2: r.chi2,
            chi2_dof: fit_dof(used, prior),
            confidence: paper::confidence(&pose.centre, id, self.rho),
            spots_used: used,
        }
    }
}

/// Degrees of freedom of a fit: two residuals per spot and two for the gravity prior, less
/// the six pose parameters.
fn fit_dof(spots: usize, prior: bool) -> u32 {
    (2 * spots as u32 + if prior { 2 } else { 0 }).saturating_sub(6)
}
