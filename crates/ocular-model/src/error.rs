//! Typed errors raised while building a [`crate::Model`].

use thiserror::Error;

/// Where in a source file an element sits (1-based line and column).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Location {
    /// Line, counting from 1.
    pub line: u32,
    /// Column, counting from 1.
    pub column: u32,
}

impl std::fmt::Display for Location {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "line {}, column {}", self.line, self.column)
    }
}

/// Everything that can go wrong while reading or validating a model.
#[derive(Debug, Error)]
pub enum ModelError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// Path that was read.
        path: String,
        /// Underlying I/O error.
        source: std::io::Error,
    },
    /// The text is not well-formed XML.
    #[error("malformed XML: {0}")]
    Xml(String),
    /// The document is XML but not an OpenSim model.
    #[error("not an OpenSim model document: {0}")]
    NotAModel(String),
    /// An element that would change the dynamics is not supported by ocular.
    #[error("unsupported element <{element}> '{name}' at {at}: {why}")]
    Unsupported {
        /// The XML tag.
        element: String,
        /// The `name` attribute, or empty.
        name: String,
        /// Where it is in the file.
        at: Location,
        /// Why it cannot be honoured.
        why: String,
    },
    /// A value could not be parsed.
    #[error("<{element}> at {at}: cannot parse '{text}' as {expected}")]
    Parse {
        /// The XML tag holding the value.
        element: String,
        /// Where it is.
        at: Location,
        /// The offending text.
        text: String,
        /// What was expected (e.g. "a number", "3 numbers").
        expected: String,
    },
    /// A name refers to nothing in the model.
    #[error("{kind} '{name}' referenced at {at} does not exist")]
    UnknownReference {
        /// What was looked up ("body", "coordinate", "wrap object", ...).
        kind: &'static str,
        /// The name that was not found.
        name: String,
        /// Where the reference is.
        at: Location,
    },
    /// A parameter is outside its valid range.
    #[error("{owner}: field `{field}` = {value} is invalid: {why}")]
    InvalidParameter {
        /// The component that owns the field (e.g. the muscle's name).
        owner: String,
        /// The field's name.
        field: &'static str,
        /// The offending value.
        value: f64,
        /// Which constraint it breaks.
        why: &'static str,
    },
    /// An expression (ExpressionBasedCoordinateForce) does not compile.
    #[error("<{element}> '{name}' at {at}: {source}")]
    Expression {
        /// The XML tag.
        element: String,
        /// The `name` attribute.
        name: String,
        /// Where it is.
        at: Location,
        /// What is wrong with the expression.
        source: Box<crate::expr::ExprError>,
    },
    /// The model lacks what a task or tool reads (its eyes' lines of sight).
    #[error("the model has no {0}")]
    Missing(String),
    /// A curve's parameters do not define a valid curve.
    #[error("curve {curve}: {why}")]
    InvalidCurve {
        /// The curve's name.
        curve: String,
        /// What is wrong.
        why: String,
    },
}
