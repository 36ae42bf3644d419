//! Eye-movement metrics on binocular trajectories written by
//! `ocular simulate` (or recorded from the environment).
//!
//! # Input
//!
//! A CSV with a header; columns may come in any order and extra columns are
//! ignored. Required: `time` (s) and the markers `REye.x/.y/.z`,
//! `LEye.x/.y/.z` (eye centres, m) and `RPOG.x/.y/.z`, `LPOG.x/.y/.z`
//! (points on each line of sight, m), all in the ground frame: x forward
//! (the line of sight at primary position), y up, z horizontal (towards
//! the subject's right: the paper model's right eye sits at z = +0.03 m,
//! the left at −0.03 m). Optional,
//! each all-or-nothing: an eye's joint angles ([`ANGLE_COLUMNS`], rad: the
//! globe joint's body-fixed X-Y-Z rotation, X being torsion), needed only
//! for [Listing's plane](mod@listing); and a target `target.x/.y/.z` (m),
//! needed only for [pursuit](mod@pursuit) and the vergence error.
//!
//! # Metrics
//!
//! - [`saccades`]: velocity-threshold detection with onset and offset
//!   extended to where the movement starts and stops; amplitude, duration,
//!   peak velocity.
//! - [`human`]: the human main sequence with its sources, and a ±25 % band.
//! - [`listing_plane`]: a least-squares plane through the eye's rotation
//!   vectors; its thickness measures how well Listing's law holds.
//! - [`hering()`]: pairs of right- and left-eye saccades, with left/right
//!   ratios of amplitude and peak velocity.
//! - [`pursuit()`]: desaccaded velocity gain, lag and phase against a target.
//! - [`vergence()`]: the horizontal vergence angle and its error to a target.
//! - [`analyze_to_dir`]: all of the above as JSON files and PNG figures.
//!
//! Angles in results are in degrees, times in seconds, durations and lags
//! in milliseconds, as the field names say (`_deg`, `_deg_s`, `_s`, `_ms`).

pub mod error;
pub mod hering;
pub mod human;
pub mod listing;
mod plot;
pub mod pursuit;
pub mod report;
pub mod saccade;
pub mod trajectory;
pub mod vergence;

use std::fmt;

pub use glam::DVec3;
use serde::{Deserialize, Serialize};

pub use error::{AnalysisError, Location};
pub use hering::{hering, HeringPair};
pub use listing::{listing, listing_plane, rotation_vector_deg, Listing, ListingPlane};
pub use pursuit::{pursuit, Pursuit, PursuitParams};
pub use report::{
    analyze_csv_to_dir, analyze_episodes_to_dir, analyze_to_dir, AnalysisOptions, EyeSummary,
    Summary,
};
pub use saccade::{saccades, Saccade, SaccadeParams};
pub use trajectory::{EyeSamples, Trajectory, ANGLE_COLUMNS};
pub use vergence::{vergence, vergence_deg, Vergence};

/// Which eye.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Eye {
    /// The right eye (markers `REye`, `RPOG`).
    Right,
    /// The left eye (markers `LEye`, `LPOG`).
    Left,
}

impl Eye {
    /// Both eyes, right first.
    pub const BOTH: [Eye; 2] = [Eye::Right, Eye::Left];

    /// 0 for the right eye, 1 for the left.
    pub(crate) fn index(self) -> usize {
        match self {
            Eye::Right => 0,
            Eye::Left => 1,
        }
    }

    /// The marker-name prefix, `R` or `L`.
    pub(crate) fn marker_prefix(self) -> &'static str {
        match self {
            Eye::Right => "R",
            Eye::Left => "L",
        }
    }
}

impl fmt::Display for Eye {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Eye::Right => "right",
            Eye::Left => "left",
        })
    }
}
