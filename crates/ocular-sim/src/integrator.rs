//! Integrator specs (parsed from `tsit5:1e-4`, `rk4:4`, …), the embedded
//! Runge–Kutta tableaux, and the pole and turn-rate rules both steppers share.

use crate::error::SimError;

/// Tolerance of the default integrator ([`Integrator::Tsit5`]).
pub const DEFAULT_TOLERANCE: f64 = 1e-4;

/// Explicit integrators. Fixed-step ones split each control interval into
/// `substeps` equal steps, and hand an interval to the default integrator
/// when an eye starts or ends it within 20° of the Euler singularity or
/// turning more than 0.1 rad per substep; they take activations from their
/// closed-form solution ([`crate::activation_path`]), not from their
/// stages. The adaptive ones control the local error of the mechanical state
/// (activations come from the same closed form at every stage), 100× tighter
/// within 20° of the Euler pole, and reject a step whose stage samples a
/// tissue ramp that the step crosses in a fraction of its length. Fixed steps are for
/// rigid-tendon models: the fibre-length ODE of an elastic tendon is stiff
/// (`rk4:4` missed OpenSim by degrees on the elastic golden variants), so
/// a globe with an elastic-tendon muscle always runs with error control.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Integrator {
    /// Classic 4th-order Runge–Kutta (4 evaluations per substep).
    Rk4 {
        /// Substeps per control interval.
        substeps: u32,
    },
    /// RK4 with as few substeps as each eye's speed allows: `fewest` while
    /// the eye turns at most 0.1 rad per substep at both ends of the
    /// interval, more up to `most`, which is kept while the turn is at most
    /// 0.2 rad per substep; faster intervals go to the default integrator.
    /// Like every fixed-step method it paces each globe (each independent
    /// part of the plant) on its own. `rk4:2-3` takes 11.2 evaluations per
    /// bench-load step, against 16.1 for `rk4:3` and 18.1 for `rk4:4`, but
    /// misses the accuracy limits after a pass near the Euler pole (docs/validation.md).
    Rk4Paced {
        /// Fewest substeps per control interval.
        fewest: u32,
        /// Most substeps per control interval.
        most: u32,
    },
    /// Kutta's 3rd-order method (3 evaluations per substep).
    Rk3 {
        /// Substeps per control interval.
        substeps: u32,
    },
    /// Dormand–Prince 5(4) with error control: the RMS over the mechanical
    /// state of each component's local error per step, divided by its scale,
    /// is kept below `tolerance`. The scales are absolute: 1 rad for angles,
    /// 1 rad/s for speeds, and a tenth of the tendon's toe stretch (m) for
    /// fibre lengths; activations are exact.
    Dp5 {
        /// Absolute local error tolerance, in units of each component's scale.
        tolerance: f64,
    },
    /// Tsitouras 5(4) (Tsitouras 2011, Comput Math Appl 62:770): the same
    /// seven-stage, first-same-as-last form and error control as [`Integrator::Dp5`],
    /// with coefficients chosen for a smaller principal error.
    Tsit5 {
        /// Absolute local error tolerance, in units of each component's scale.
        tolerance: f64,
    },
}

impl Default for Integrator {
    /// Tsitouras 5(4) at tolerance 1e-4. On the committed suite and the 48
    /// generated sequences (`tools/opensim_golden.py --family`) it stays
    /// within 0.05° RMS / 0.2° max / 1 % F_max of OpenSim, and within half
    /// that before any pass near the Euler pole, at this tolerance and at
    /// 0.6–1.25 times it, exact or tabulated (test
    /// `the_default_meets_the_limits_at_neighbouring_tolerances_too`).
    fn default() -> Self {
        Integrator::adaptive(DEFAULT_TOLERANCE)
    }
}

impl Integrator {
    /// The default method ([`Integrator::Tsit5`]) at another tolerance.
    pub fn adaptive(tolerance: f64) -> Self {
        Integrator::Tsit5 { tolerance }
    }

    /// The embedded pair and tolerance of an adaptive integrator.
    pub(crate) fn pair(&self) -> Option<(&'static Tableau, f64)> {
        match *self {
            Integrator::Dp5 { tolerance } => Some((&DOPRI5, tolerance)),
            Integrator::Tsit5 { tolerance } => Some((&TSIT5, tolerance)),
            Integrator::Rk4 { .. } | Integrator::Rk4Paced { .. } | Integrator::Rk3 { .. } => None,
        }
    }

    /// Fixed substep counts to try, fewest first, and the turn per substep
    /// (rad) allowed at the most.
    pub(crate) fn substeps(&self) -> (u32, u32, f64) {
        match *self {
            Integrator::Rk4 { substeps } | Integrator::Rk3 { substeps } => {
                (substeps.max(1), substeps.max(1), MAX_TURN)
            }
            Integrator::Rk4Paced { fewest, most } => {
                (fewest.max(1), most.max(fewest).max(1), PACED_MAX_TURN)
            }
            Integrator::Dp5 { .. } | Integrator::Tsit5 { .. } => (1, 1, MAX_TURN),
        }
    }
}

impl std::fmt::Display for Integrator {
    /// The spec that [`Integrator`]'s `FromStr` reads back.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match *self {
            Integrator::Rk4 { substeps } => write!(f, "rk4:{substeps}"),
            Integrator::Rk4Paced { fewest, most } => write!(f, "rk4:{fewest}-{most}"),
            Integrator::Rk3 { substeps } => write!(f, "rk3:{substeps}"),
            Integrator::Dp5 { tolerance } => write!(f, "dp5:{tolerance:e}"),
            Integrator::Tsit5 { tolerance } => write!(f, "tsit5:{tolerance:e}"),
        }
    }
}

/// Most substeps per control step an integrator spec may ask for: 10 µs
/// substeps, far finer than this plant needs; a million would take seconds
/// per control step.
pub const MAX_SUBSTEPS: u32 = 1000;

impl std::str::FromStr for Integrator {
    type Err = SimError;

    /// `default` (`tsit5:1e-4`), `tsit5:TOL`, `dp5:TOL` (absolute
    /// tolerance in (0, 1); 1e-6 without one), `rk4:N`, `rk3:N` (1 ≤ N ≤
    /// [`MAX_SUBSTEPS`] substeps per control step; 4 without one) or
    /// `rk4:M-N` ([`Integrator::Rk4Paced`], 1 ≤ M ≤ N ≤ [`MAX_SUBSTEPS`]).
    fn from_str(s: &str) -> Result<Self, SimError> {
        let bad = |why: &str| SimError::InvalidIntegrator(format!("'{s}': {why}"));
        if s == "default" {
            return Ok(Integrator::default());
        }
        let (name, arg) = s.split_once(':').unwrap_or((s, ""));
        let count = |v: &str| -> Result<u32, SimError> {
            match v.parse::<u32>() {
                Ok(n) if (1..=MAX_SUBSTEPS).contains(&n) => Ok(n),
                _ => Err(bad(&format!(
                    "substeps must be a whole number from 1 to {MAX_SUBSTEPS}"
                ))),
            }
        };
        match name {
            "rk4" if arg.contains('-') => {
                let (a, b) = arg.split_once('-').unwrap_or((arg, ""));
                let (fewest, most) = (count(a)?, count(b)?);
                if most < fewest {
                    return Err(bad("a substep range M-N needs M <= N"));
                }
                Ok(Integrator::Rk4Paced { fewest, most })
            }
            "rk4" | "rk3" => {
                let substeps = if arg.is_empty() { 4 } else { count(arg)? };
                Ok(if name == "rk4" {
                    Integrator::Rk4 { substeps }
                } else {
                    Integrator::Rk3 { substeps }
                })
            }
            "dp5" | "tsit5" => {
                let tolerance = if arg.is_empty() {
                    1e-6
                } else {
                    arg.parse::<f64>()
                        .map_err(|_| bad("the tolerance is not a number"))?
                };
                if !(tolerance > 0.0 && tolerance < 1.0) {
                    return Err(bad("the tolerance must be in (0, 1)"));
                }
                Ok(if name == "dp5" {
                    Integrator::Dp5 { tolerance }
                } else {
                    Integrator::Tsit5 { tolerance }
                })
            }
            _ => Err(bad(
                "unknown integrator (default, tsit5:TOL, dp5:TOL, rk4:N, rk4:M-N or rk3:N)",
            )),
        }
    }
}

/// |cos q₂| below which fixed-step integration hands over (q₂ ≈ 70°).
pub(crate) const SINGULAR_COS: f64 = 0.342;

/// Largest turn per fixed substep, rad, before the interval hands over: an
/// eye tumbling through the singularity spins at thousands of °/s, and fixed
/// steps there feed energy into it until it runs away.
pub(crate) const MAX_TURN: f64 = 0.1;

/// The same for the most substeps of [`Integrator::Rk4Paced`], rad: with
/// exact activations (before the tissue-ramp stepping) `rk4:3` met the limits
/// up to 0.3 rad on the golden suite; fewer substeps did not beyond 0.1 rad
/// (`rk4:2` reached 0.28° at 0.15).
pub(crate) const PACED_MAX_TURN: f64 = 0.2;

/// Whether in state `x` one of `joints` is within 20° of the singularity or
/// turns faster than `turn` rad per step of `h` s.
pub(crate) fn near_singular(x: &[f64], n_dof: usize, joints: &[usize], h: f64, turn: f64) -> bool {
    joints.iter().any(|&j| {
        x[3 * j + 1].cos().abs() < SINGULAR_COS
            || x[n_dof + 3 * j..n_dof + 3 * j + 3]
                .iter()
                .any(|w| w.abs() * h > turn)
    })
}

/// A seven-stage, first-same-as-last embedded pair of order 5(4): stage
/// rows `a` (the last is the 5th-order weights) and error weights `e`
/// (5th- minus 4th-order weights).
pub(crate) struct Tableau {
    pub(crate) a: [[f64; 6]; 6],
    pub(crate) e: [f64; 7],
}

/// Dormand–Prince 5(4) (Dormand & Prince 1980).
pub(crate) const DOPRI5: Tableau = Tableau {
    a: [
        [1.0 / 5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0, 0.0],
        [44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0, 0.0],
        [
            19372.0 / 6561.0,
            -25360.0 / 2187.0,
            64448.0 / 6561.0,
            -212.0 / 729.0,
            0.0,
            0.0,
        ],
        [
            9017.0 / 3168.0,
            -355.0 / 33.0,
            46732.0 / 5247.0,
            49.0 / 176.0,
            -5103.0 / 18656.0,
            0.0,
        ],
        [
            35.0 / 384.0,
            0.0,
            500.0 / 1113.0,
            125.0 / 192.0,
            -2187.0 / 6784.0,
            11.0 / 84.0,
        ],
    ],
    e: [
        71.0 / 57600.0,
        0.0,
        -71.0 / 16695.0,
        71.0 / 1920.0,
        -17253.0 / 339200.0,
        22.0 / 525.0,
        -1.0 / 40.0,
    ],
};

/// Tsitouras 5(4) (Tsitouras 2011, table 1).
pub(crate) const TSIT5: Tableau = Tableau {
    a: [
        [0.161, 0.0, 0.0, 0.0, 0.0, 0.0],
        [-0.008480655492356989, 0.335480655492357, 0.0, 0.0, 0.0, 0.0],
        [
            2.8971530571054935,
            -6.359448489975075,
            4.3622954328695815,
            0.0,
            0.0,
            0.0,
        ],
        [
            5.325864828439257,
            -11.748883564062828,
            7.4955393428898365,
            -0.09249506636175525,
            0.0,
            0.0,
        ],
        [
            5.86145544294642,
            -12.92096931784711,
            8.159367898576159,
            -0.071584973281401,
            -0.028269050394068383,
            0.0,
        ],
        [
            0.09646076681806523,
            0.01,
            0.4798896504144996,
            1.379008574103742,
            -3.290069515436081,
            2.324710524099774,
        ],
    ],
    e: [
        -0.001780011052225777,
        -0.0008164344596567469,
        0.007880878010261995,
        -0.1447110071732629,
        0.5823571654525552,
        -0.45808210592918697,
        1.0 / 66.0,
    ],
};

serde_as_spec!(Integrator);
