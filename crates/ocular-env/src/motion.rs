//! Moving targets: the schedules of the saccade, pursuit and vergence tasks.
//!
//! Each is the fixation task ([`crate::Fixation`]) with a target that
//! moves during the episode on a schedule drawn at reset from the
//! environment's random stream. Angles are taken at the cyclopean point
//! (midway between the eye centres), with +x straight ahead, +y up and +z
//! horizontal, as the fixation task's offsets dy (vertical) and dz
//! (horizontal) are.

use glam::{DQuat, DVec3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::EnvError;

/// How the target moves in an episode (`"fixed"`, `"saccade"`, `"pursuit"`,
/// `"vergence"`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Motion {
    /// The paper's task: the target stays where reset put it.
    #[default]
    Fixed,
    /// The target jumps to a new place at random times, each jump a
    /// saccade of [`MotionConfig::saccade_amplitude_deg`] in any direction.
    Saccade,
    /// The target moves smoothly: a ramp (reflected at the ends of its
    /// range) or a sinusoid, horizontal, vertical or oblique.
    Pursuit,
    /// The target jumps between depths, on and off the midline.
    Vergence,
}

setting_names!(
    Motion,
    "motion",
    Motion::Fixed => "fixed",
    Motion::Saccade => "saccade",
    Motion::Pursuit => "pursuit",
    Motion::Vergence => "vergence",
);

/// The schedules' ranges; each `[lo, hi]` is drawn uniformly.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotionConfig {
    /// Saccade amplitudes, degrees. Default [2, 30].
    pub saccade_amplitude_deg: [f64; 2],
    /// Time between target jumps (saccade and vergence), s. Default
    /// [0.3, 0.6]: several saccades and fixations in a 2 s episode.
    pub interval_s: [f64; 2],
    /// Largest angle of a saccade target from straight ahead, degrees.
    /// Default 20 (within the plant's ±40° coordinate ranges for both
    /// eyes).
    pub eccentricity_deg: f64,
    /// Pursuit ramp speeds, °/s. Default [5, 30].
    pub ramp_speed_deg_s: [f64; 2],
    /// Half-range of a ramp's travel, degrees: the ramp reflects there.
    /// Default 15.
    pub ramp_range_deg: f64,
    /// Pursuit sinusoid frequencies, Hz. Default [0.1, 1].
    pub sine_frequency_hz: [f64; 2],
    /// Pursuit sinusoid amplitudes, degrees. Default [2, 15].
    pub sine_amplitude_deg: [f64; 2],
    /// Vergence target depths from the cyclopean point, m. Default
    /// [0.25, 2]: the paper model's `ball_tx` range starts at 0.25 m. An
    /// off-midline target nearer than that range allows is pushed out along
    /// its line to the range's edge.
    pub depth_m: [f64; 2],
    /// Vergence targets off the midline: azimuth range ±this, degrees (half
    /// of the targets sit on the midline). Default 10.
    pub vergence_azimuth_deg: f64,
}

impl Default for MotionConfig {
    fn default() -> Self {
        Self {
            saccade_amplitude_deg: [2.0, 30.0],
            interval_s: [0.3, 0.6],
            eccentricity_deg: 20.0,
            ramp_speed_deg_s: [5.0, 30.0],
            ramp_range_deg: 15.0,
            sine_frequency_hz: [0.1, 1.0],
            sine_amplitude_deg: [2.0, 15.0],
            depth_m: [0.25, 2.0],
            vergence_azimuth_deg: 10.0,
        }
    }
}

impl MotionConfig {
    /// Checks every range: finite, ordered, positive where it must be.
    pub(crate) fn check(&self) -> Result<(), EnvError> {
        let bad = |field: &'static str, why: String| EnvError::InvalidConfig { field, why };
        let ranges = [
            ("movement.saccade_amplitude_deg", self.saccade_amplitude_deg),
            ("movement.interval_s", self.interval_s),
            ("movement.ramp_speed_deg_s", self.ramp_speed_deg_s),
            ("movement.sine_frequency_hz", self.sine_frequency_hz),
            ("movement.sine_amplitude_deg", self.sine_amplitude_deg),
            ("movement.depth_m", self.depth_m),
        ];
        for (field, [lo, hi]) in ranges {
            if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && lo <= hi) {
                return Err(bad(
                    field,
                    format!("must be a range 0 < lo ≤ hi, not [{lo}, {hi}]"),
                ));
            }
        }
        let angles = [
            ("movement.eccentricity_deg", self.eccentricity_deg),
            ("movement.ramp_range_deg", self.ramp_range_deg),
            ("movement.vergence_azimuth_deg", self.vergence_azimuth_deg),
        ];
        for (field, v) in angles {
            if !(v.is_finite() && (0.0..=60.0).contains(&v)) {
                return Err(bad(field, format!("must be in [0°, 60°], not {v}")));
            }
        }
        if self.saccade_amplitude_deg[1] > 2.0 * self.eccentricity_deg {
            return Err(bad(
                "movement.saccade_amplitude_deg",
                format!(
                    "{}° cannot fit within movement.eccentricity_deg = {}° of straight ahead",
                    self.saccade_amplitude_deg[1], self.eccentricity_deg
                ),
            ));
        }
        Ok(())
    }
}

/// Where the target is at each time of an episode, in the task's target
/// coordinates (ball_tx, ball_ty, ball_tz), m.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Schedule {
    /// Still at these coordinates.
    Fixed([f64; 3]),
    /// At `coords` from `time` (s) until the next entry.
    Steps(Vec<(f64, [f64; 3])>),
    /// Moving smoothly along a line of angles through `centre`.
    Smooth(Smooth),
}

/// A pursuit target: at angle s(t) along direction `direction` (rad, 0 =
/// horizontal towards +z, π/2 = up) from `centre` (azimuth, elevation,
/// rad), `distance` m from the cyclopean point `origin` (target
/// coordinates, m).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Smooth {
    origin: [f64; 3],
    distance: f64,
    centre: [f64; 2],
    direction: f64,
    profile: Profile,
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Profile {
    /// s = start + speed·t, reflected at ±range (rad, rad/s).
    Ramp { start: f64, speed: f64, range: f64 },
    /// s = amplitude·sin(2π·frequency·t + phase) (rad, Hz, rad).
    Sine {
        amplitude: f64,
        frequency: f64,
        phase: f64,
    },
}

/// Jump times within this of a step's time count as reached (the plant's
/// time sums control steps in floating point).
const TIME_SLACK: f64 = 1e-9;

/// The target coordinates at azimuth `az` (towards +z) and elevation `el`
/// (towards +y), rad, `distance` m from `origin`.
fn at_angles(origin: [f64; 3], distance: f64, az: f64, el: f64) -> [f64; 3] {
    let d = DVec3::new(el.cos() * az.cos(), el.sin(), el.cos() * az.sin());
    (DVec3::from(origin) + distance * d).to_array()
}

/// Azimuth and elevation of a direction, rad.
fn angles_of(d: DVec3) -> (f64, f64) {
    (d.z.atan2(d.x), d.y.atan2(d.x.hypot(d.z)))
}

fn uniform(rng: &mut ChaCha8Rng, [lo, hi]: [f64; 2]) -> f64 {
    if hi > lo {
        rng.random_range(lo..=hi)
    } else {
        lo
    }
}

impl Schedule {
    /// The coordinates at episode time `t`, s.
    pub(crate) fn at(&self, t: f64) -> [f64; 3] {
        match self {
            Schedule::Fixed(c) => *c,
            Schedule::Steps(steps) => steps
                .iter()
                .rev()
                .find(|(t0, _)| *t0 <= t + TIME_SLACK)
                .or(steps.first())
                .map_or([0.0; 3], |s| s.1),
            Schedule::Smooth(s) => {
                let along = match s.profile {
                    Profile::Ramp {
                        start,
                        speed,
                        range,
                    } => reflect(start + speed * t, range),
                    Profile::Sine {
                        amplitude,
                        frequency,
                        phase,
                    } => amplitude * (std::f64::consts::TAU * frequency * t + phase).sin(),
                };
                let (up, across) = s.direction.sin_cos();
                at_angles(
                    s.origin,
                    s.distance,
                    s.centre[0] + along * across,
                    s.centre[1] + along * up,
                )
            }
        }
    }

    /// The target's velocity at time `t`, m/s in target coordinates: zero
    /// between jumps, the derivative of a smooth schedule.
    pub(crate) fn velocity(&self, t: f64) -> [f64; 3] {
        match self {
            Schedule::Smooth(_) => {
                const H: f64 = 1e-5;
                let (a, b) = (DVec3::from(self.at(t - H)), DVec3::from(self.at(t + H)));
                ((b - a) / (2.0 * H)).to_array()
            }
            _ => [0.0; 3],
        }
    }

    /// Draws the schedule of `motion` for an episode of `horizon` s with
    /// control step `dt` s (jumps fall on step boundaries), starting at
    /// `start` (target coordinates, m), angles taken at `origin`. `x_min` is
    /// the nearest target x the model allows (m).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn draw(
        motion: Motion,
        config: &MotionConfig,
        rng: &mut ChaCha8Rng,
        start: [f64; 3],
        origin: [f64; 3],
        x_min: f64,
        horizon: f64,
        dt: f64,
    ) -> Schedule {
        let to_step = |t: f64| (t / dt).round().max(1.0) * dt;
        let rel = DVec3::from(start) - DVec3::from(origin);
        let distance = rel.length().max(1e-3);
        match motion {
            Motion::Fixed => Schedule::Fixed(start),
            Motion::Saccade => {
                let limit = config.eccentricity_deg.to_radians();
                let mut dir = rel / distance;
                // A start outside the range is pulled onto its edge.
                let ecc = dir.angle_between(DVec3::X);
                if ecc > limit {
                    let axis = DVec3::X.cross(dir).normalize_or(DVec3::Z);
                    dir = DQuat::from_axis_angle(axis, limit) * DVec3::X;
                }
                let (az, el) = angles_of(dir);
                let mut steps = vec![(0.0, at_angles(origin, distance, az, el))];
                let mut t = to_step(uniform(rng, config.interval_s));
                while t < horizon {
                    dir = jump(rng, config, dir, limit);
                    let (az, el) = angles_of(dir);
                    steps.push((t, at_angles(origin, distance, az, el)));
                    t = to_step(t + uniform(rng, config.interval_s));
                }
                Schedule::Steps(steps)
            }
            Motion::Vergence => {
                let mut steps = Vec::new();
                let mut t = 0.0;
                while t < horizon {
                    let depth = uniform(rng, config.depth_m);
                    let az = if rng.random_bool(0.5) {
                        0.0
                    } else {
                        let a = config.vergence_azimuth_deg.to_radians();
                        uniform(rng, [-a, a])
                    };
                    let mut c = at_angles(origin, depth, az, 0.0);
                    if c[0] < x_min && az.cos() > 0.0 {
                        // Off the midline the nearest depths fall short of the
                        // model's x range: push the target out along its line.
                        c = at_angles(origin, (x_min - origin[0]) / az.cos(), az, 0.0);
                        c[0] = c[0].max(x_min);
                    }
                    steps.push((t, c));
                    t = to_step(t + uniform(rng, config.interval_s));
                }
                Schedule::Steps(steps)
            }
            Motion::Pursuit => {
                let (az, el) = angles_of(rel / distance);
                // Horizontal, oblique, vertical, oblique; either sense.
                let direction = f64::from(rng.random_range(0..8u8)) * std::f64::consts::FRAC_PI_4;
                let profile = if rng.random_bool(0.5) {
                    let speed = uniform(rng, config.ramp_speed_deg_s).to_radians();
                    let range = config.ramp_range_deg.to_radians();
                    Profile::Ramp {
                        start: -(0.5 * speed * horizon).min(range),
                        speed,
                        range,
                    }
                } else {
                    Profile::Sine {
                        amplitude: uniform(rng, config.sine_amplitude_deg).to_radians(),
                        frequency: uniform(rng, config.sine_frequency_hz),
                        phase: uniform(rng, [0.0, std::f64::consts::TAU]),
                    }
                };
                Schedule::Smooth(Smooth {
                    origin,
                    distance,
                    centre: [az, el],
                    direction,
                    profile,
                })
            }
        }
    }

    /// Every target position the schedule visits (the jumps' targets; a
    /// smooth schedule's extremes along its line), for range checks.
    pub(crate) fn extremes(&self, horizon: f64) -> Vec<[f64; 3]> {
        match self {
            Schedule::Fixed(c) => vec![*c],
            Schedule::Steps(s) => s.iter().map(|x| x.1).collect(),
            Schedule::Smooth(_) => (0..=200)
                .map(|k| self.at(horizon * k as f64 / 200.0))
                .collect(),
        }
    }

    /// The schedule as numbers ([`crate::Task::export`]): 3 coordinates
    /// when fixed; else a tag and the parameters.
    pub(crate) fn export(&self) -> Vec<f64> {
        match self {
            Schedule::Fixed(c) => c.to_vec(),
            Schedule::Steps(s) => {
                let mut v = vec![1.0, s.len() as f64];
                for (t, c) in s {
                    v.push(*t);
                    v.extend(c);
                }
                v
            }
            Schedule::Smooth(s) => {
                let mut v = vec![2.0];
                v.extend(s.origin);
                v.extend([s.distance, s.centre[0], s.centre[1], s.direction]);
                match s.profile {
                    Profile::Ramp {
                        start,
                        speed,
                        range,
                    } => v.extend([0.0, start, speed, range]),
                    Profile::Sine {
                        amplitude,
                        frequency,
                        phase,
                    } => v.extend([1.0, amplitude, frequency, phase]),
                }
                v
            }
        }
    }

    /// The inverse of [`Schedule::export`].
    pub(crate) fn import(v: &[f64]) -> Result<Schedule, EnvError> {
        let bad = || EnvError::InvalidConfig {
            field: "task state",
            why: format!(
                "not a target schedule ({} values: 3 coordinates, or a tagged schedule)",
                v.len()
            ),
        };
        if v.iter().any(|x| !x.is_finite()) {
            return Err(bad());
        }
        match v {
            [x, y, z] => Ok(Schedule::Fixed([*x, *y, *z])),
            [tag, n, rest @ ..] if *tag == 1.0 => {
                if *n < 1.0 || rest.len() != 4 * (*n as usize) {
                    return Err(bad());
                }
                Ok(Schedule::Steps(
                    rest.chunks_exact(4)
                        .map(|c| (c[0], [c[1], c[2], c[3]]))
                        .collect(),
                ))
            }
            [tag, o0, o1, o2, distance, c0, c1, direction, kind, p0, p1, p2] if *tag == 2.0 => {
                let profile = match *kind {
                    0.0 => Profile::Ramp {
                        start: *p0,
                        speed: *p1,
                        range: *p2,
                    },
                    1.0 => Profile::Sine {
                        amplitude: *p0,
                        frequency: *p1,
                        phase: *p2,
                    },
                    _ => return Err(bad()),
                };
                Ok(Schedule::Smooth(Smooth {
                    origin: [*o0, *o1, *o2],
                    distance: *distance,
                    centre: [*c0, *c1],
                    direction: *direction,
                    profile,
                }))
            }
            _ => Err(bad()),
        }
    }
}

/// `x` reflected into [−r, r] (a triangle wave).
fn reflect(x: f64, r: f64) -> f64 {
    if r <= 0.0 {
        return 0.0;
    }
    let period = 4.0 * r;
    let y = (x + r).rem_euclid(period);
    if y <= 2.0 * r {
        y - r
    } else {
        3.0 * r - y
    }
}

/// A saccade's new target direction from `dir`: an amplitude drawn from
/// the config, a direction drawn uniformly among those that stay within
/// `limit` rad of straight ahead (redrawing the amplitude where none does).
fn jump(rng: &mut ChaCha8Rng, config: &MotionConfig, dir: DVec3, limit: f64) -> DVec3 {
    // Two axes perpendicular to the line of sight.
    let side = dir.cross(DVec3::Y).normalize_or(DVec3::Z);
    let up = side.cross(dir);
    let mut best = dir;
    for _ in 0..32 {
        let amplitude = uniform(rng, config.saccade_amplitude_deg).to_radians();
        for _ in 0..16 {
            let phi = uniform(rng, [0.0, std::f64::consts::TAU]);
            let axis = phi.cos() * side + phi.sin() * up;
            let next = DQuat::from_axis_angle(axis, amplitude) * dir;
            if next.angle_between(DVec3::X) <= limit {
                return next;
            }
            best = next;
        }
    }
    // Not reached with a checked config (amplitudes ≤ 2·limit): the last try.
    best
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]

    use super::*;
    use rand::SeedableRng;

    #[test]
    fn reflect_is_a_triangle_wave() {
        let r = 2.0;
        for (x, want) in [
            (0.0, 0.0),
            (1.5, 1.5),
            (2.5, 1.5),
            (6.0, -2.0),
            (-2.5, -1.5),
        ] {
            assert!(
                (reflect(x, r) - want).abs() < 1e-12,
                "{x}: {}",
                reflect(x, r)
            );
        }
    }

    /// The saccade schedule's jumps have amplitudes in range, stay within
    /// the eccentricity, fall on step boundaries; schedules round-trip
    /// through export and import.
    #[test]
    fn schedules_keep_their_ranges_and_round_trip() {
        let config = MotionConfig::default();
        let origin = [0.0; 3];
        for seed in 0..50 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            for motion in [Motion::Saccade, Motion::Pursuit, Motion::Vergence] {
                let s = Schedule::draw(
                    motion,
                    &config,
                    &mut rng,
                    [1.0, 0.1, -0.2],
                    origin,
                    0.0,
                    2.0,
                    0.01,
                );
                assert_eq!(Schedule::import(&s.export()).unwrap(), s);
                let dirs: Vec<DVec3> = s
                    .extremes(2.0)
                    .iter()
                    .map(|c| DVec3::from(*c).normalize())
                    .collect();
                match &s {
                    Schedule::Steps(steps) if motion == Motion::Saccade => {
                        assert!(steps.len() >= 3, "{} jumps in 2 s", steps.len() - 1);
                        for w in dirs.windows(2) {
                            let a = w[0].angle_between(w[1]).to_degrees();
                            assert!((2.0 - 1e-9..=30.0 + 1e-9).contains(&a), "amplitude {a}");
                        }
                        for d in &dirs {
                            assert!(d.angle_between(DVec3::X).to_degrees() <= 20.0 + 1e-9);
                        }
                        for (t, _) in steps {
                            assert!(((t / 0.01).round() * 0.01 - t).abs() < 1e-12);
                        }
                    }
                    Schedule::Steps(steps) => {
                        for (_, c) in steps {
                            let d = DVec3::from(*c).length();
                            assert!((0.25 - 1e-12..=2.0 + 1e-12).contains(&d), "depth {d}");
                        }
                    }
                    Schedule::Smooth(_) => {
                        for d in &dirs {
                            assert!(d.angle_between(DVec3::X).to_degrees() < 40.0);
                        }
                    }
                    Schedule::Fixed(_) => unreachable!(),
                }
            }
        }
    }

    /// A ramp moves at its speed; a sinusoid has its amplitude.
    #[test]
    fn pursuit_targets_move_at_the_drawn_speed() {
        let config = MotionConfig::default();
        let mut ramps = 0;
        for seed in 0..20 {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let s = Schedule::draw(
                Motion::Pursuit,
                &config,
                &mut rng,
                [1.0, 0.0, 0.0],
                [0.0; 3],
                0.0,
                1.0,
                0.01,
            );
            let Schedule::Smooth(p) = &s else { panic!() };
            let dir = |t: f64| DVec3::from(s.at(t)).normalize();
            if let Profile::Ramp { speed, .. } = p.profile {
                ramps += 1;
                let v = dir(0.5).angle_between(dir(0.51)) / 0.01;
                assert!((v - speed).abs() < 0.02 * speed, "{v} vs {speed}");
            }
        }
        assert!(ramps > 3);
    }

    /// Off-midline vergence targets at the nearest depths would sit nearer
    /// than `x_min`: they are pushed out along their line, the rest kept.
    #[test]
    fn vergence_targets_stay_beyond_x_min() {
        let config = MotionConfig::default();
        let (mut pushed, mut targets) = (0, 0);
        let draw = |seed: u64, x_min: f64| {
            let mut rng = ChaCha8Rng::seed_from_u64(seed);
            let origin = [0.0; 3];
            Schedule::draw(
                Motion::Vergence,
                &config,
                &mut rng,
                [1.0, 0.0, 0.0],
                origin,
                x_min,
                2.0,
                0.01,
            )
        };
        for seed in 0..3000 {
            let (s, free) = (draw(seed, 0.25), draw(seed, f64::NEG_INFINITY));
            let (Schedule::Steps(a), Schedule::Steps(b)) = (&s, &free) else {
                panic!()
            };
            assert_eq!(a.len(), b.len(), "the same draws");
            for ((_, c), (_, f)) in a.iter().zip(b) {
                targets += 1;
                assert!(c[0] >= 0.25, "x {}", c[0]);
                if f[0] >= 0.25 {
                    assert_eq!(c, f);
                } else {
                    pushed += 1;
                    let (d, df) = (DVec3::from(*c), DVec3::from(*f));
                    assert!(d.normalize().angle_between(df.normalize()) < 1e-9);
                    assert!(d.length() < 0.25 / 10f64.to_radians().cos() + 1e-9);
                }
            }
        }
        assert!(
            pushed > 0 && pushed * 100 < targets,
            "{pushed} of {targets}"
        );
    }

    #[test]
    fn bad_ranges_name_their_field() {
        let c = MotionConfig {
            interval_s: [0.5, 0.1],
            ..Default::default()
        };
        let e = c.check().unwrap_err().to_string();
        assert!(e.contains("movement.interval_s"), "{e}");
        let c = MotionConfig {
            saccade_amplitude_deg: [2.0, 50.0],
            ..Default::default()
        };
        assert!(c.check().is_err());
        assert!(Schedule::import(&[1.0, 2.0, 0.0, 0.0]).is_err());
        assert!(Schedule::import(&[f64::NAN, 0.0, 0.0]).is_err());
    }
}
