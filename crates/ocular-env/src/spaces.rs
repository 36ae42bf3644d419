//! Observation and action spaces: f32 boxes with finite bounds and names.

/// A box space: each element i lies in \[low\[i\], high\[i\]\].
#[derive(Debug, Clone, PartialEq)]
pub struct BoxSpace {
    /// Lower bounds.
    pub low: Vec<f32>,
    /// Upper bounds.
    pub high: Vec<f32>,
    /// One name per element (e.g. `"target.x"`, `"rLR.activation"`).
    pub names: Vec<String>,
}

impl BoxSpace {
    /// Number of elements.
    pub fn len(&self) -> usize {
        self.low.len()
    }

    /// Whether the space has no elements.
    pub fn is_empty(&self) -> bool {
        self.low.is_empty()
    }

    /// Index of the element with this name.
    pub fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// Whether `x` lies inside the box.
    pub fn contains(&self, x: &[f32]) -> bool {
        x.len() == self.len()
            && x.iter()
                .zip(self.low.iter().zip(&self.high))
                .all(|(v, (l, h))| v.is_finite() && *v >= *l && *v <= *h)
    }
}
