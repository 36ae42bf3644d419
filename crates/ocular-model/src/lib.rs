//! The immutable eye-plant Model of ocular.
//!
//! A [`Model`] is built once — from the embedded default (the paper's OpenSim
//! model, [`default_model`]) or from any `.osim` file ([`load_osim`]) — and
//! validated; it is then shared read-only by every simulation. Stepping lives
//! in `ocular-sim`. Units are SI (m, kg, s, N, rad).
//!
//! ```
//! // The paper's model, embedded; `load_osim(path)` reads any supported .osim.
//! let model = ocular_model::default_model()?;
//! assert_eq!(model.muscles.len(), 12);
//! let same = ocular_model::parse_osim(ocular_model::DEFAULT_MODEL_XML)?;
//! assert_eq!(same.muscles[0].name, model.muscles[0].name);
//! # Ok::<(), ocular_model::ModelError>(())
//! ```

mod error;

pub mod curves;
pub mod expr;
pub mod func;
pub mod model;
pub mod osim;

pub use error::{Location, ModelError};
pub use model::*;
pub use osim::{default_model, load_osim, parse_osim, DEFAULT_MODEL_V4_XML, DEFAULT_MODEL_XML};
