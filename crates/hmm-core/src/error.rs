//! The crate's error type.

/// Everything that can go wrong in `hmm-core`.
///
/// Each variant names what was wrong and where, so a caller can report it
/// without parsing the message.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum HmmError {
    /// A model needs at least one hidden state.
    #[error("a model needs at least one hidden state")]
    NoStates,
    /// A model or a sequence needs at least one feature.
    #[error("a model needs at least one feature")]
    NoFeatures,
    /// A parameter array has the wrong shape.
    #[error("{what} has shape {found_rows}x{found_cols}, expected {expected_rows}x{expected_cols}")]
    Shape {
        /// Which parameter (`start`, `transitions`, `emission`).
        what: &'static str,
        /// Expected number of rows.
        expected_rows: usize,
        /// Expected number of columns.
        expected_cols: usize,
        /// Rows found.
        found_rows: usize,
        /// Columns found.
        found_cols: usize,
    },
    /// A parameter of an emission family is out of its range (a variance
    /// that is not positive, a covariance that is not symmetric positive
    /// definite, a rate that is negative).
    #[error("{what} of state {state}: {reason}")]
    BadParameter {
        /// Which parameter (`covars`, `lambdas`, ...).
        what: &'static str,
        /// The state it belongs to.
        state: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// A frame's value is not one its feature's family can take (NaN, a
    /// missing value, is always allowed).
    #[error("sequence {sequence}, frame {frame}, feature {feature} = {value}: {expected}")]
    BadValue {
        /// The sequence (0 for a single block of frames).
        sequence: usize,
        /// The frame (row).
        frame: usize,
        /// The feature (column).
        feature: usize,
        /// The value found.
        value: f64,
        /// What the feature's family takes.
        expected: &'static str,
    },
    /// A parameter entry is not a probability.
    #[error("{what}[{row}][{col}] = {value} is not a probability in [0, 1]")]
    NotAProbability {
        /// Which parameter.
        what: &'static str,
        /// Row of the entry (0 for the start vector).
        row: usize,
        /// Column of the entry.
        col: usize,
        /// The offending value.
        value: f64,
    },
    /// A distribution does not sum to one.
    #[error("{what} row {row} sums to {sum}, not 1 (tolerance 1e-6)")]
    NotStochastic {
        /// Which parameter (`start` or `transitions`).
        what: &'static str,
        /// Which row (0 for the start vector).
        row: usize,
        /// Its sum.
        sum: f64,
    },
    /// An observation is not 0 or 1.
    #[error("frame {frame}, feature {feature} has value {value}; observations must be 0 or 1")]
    NotBinary {
        /// Frame (time step) index.
        frame: usize,
        /// Feature index.
        feature: usize,
        /// The value found.
        value: u8,
    },
    /// The flat frame buffer does not split into whole frames.
    #[error("{len} values do not split into frames of {n_features} features")]
    RaggedFrames {
        /// Length of the buffer.
        len: usize,
        /// Features per frame.
        n_features: usize,
    },
    /// A sequence has no frames.
    #[error("sequence {sequence} has no frames")]
    EmptySequence {
        /// Index of the sequence in the input slice (0 for a single sequence).
        sequence: usize,
    },
    /// No sequences were given where some are needed.
    #[error("no sequences were given")]
    NoSequences,
    /// A sequence has a different number of features than the model.
    #[error("sequence {sequence} has {found} features per frame, the model has {expected}")]
    FeatureMismatch {
        /// Index of the sequence in the input slice.
        sequence: usize,
        /// Features of the model.
        expected: usize,
        /// Features of the sequence.
        found: usize,
    },
    /// A frame has a different number of features than expected.
    #[error("frame has {found} features, the model has {expected}")]
    FrameLength {
        /// Features of the model.
        expected: usize,
        /// Features of the frame.
        found: usize,
    },
    /// The model gives the sequence probability zero, so its posterior is undefined.
    #[error("sequence {sequence} has probability zero under the model")]
    ImpossibleSequence {
        /// Index of the sequence in the input slice.
        sequence: usize,
    },
    /// A fitting option is out of range.
    #[error("fit option `{option}` {reason}")]
    InvalidOption {
        /// Name of the option.
        option: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A state of a sparse model has no allowed transition (a final state
    /// needs an edge to itself).
    #[error("transitions row {row} has no edges; every state needs at least one (a final state, one to itself)")]
    EmptyRow {
        /// The state.
        row: usize,
    },
    /// A sparse transition edge is malformed.
    #[error("transition {row} -> {col}: {reason}")]
    BadEdge {
        /// Source state.
        row: usize,
        /// Destination state.
        col: usize,
        /// What is wrong.
        reason: String,
    },
    /// A state names an emission group that does not exist.
    #[error("state {state} is in emission group {group}, but there are {n_groups} groups")]
    BadGroup {
        /// The state.
        state: usize,
        /// Its group.
        group: usize,
        /// Number of groups (emission rows).
        n_groups: usize,
    },
    /// A saved model could not be read.
    #[error("model file: {message}")]
    Format {
        /// What is wrong, with line and column where the parser knows them.
        message: String,
    },
}

impl HmmError {
    /// The same error, a bad value located in sequence `sequence` (an
    /// error found on one sequence alone says 0).
    pub(crate) fn in_sequence(self, sequence: usize) -> Self {
        match self {
            HmmError::BadValue { frame, feature, value, expected, .. } => {
                HmmError::BadValue { sequence, frame, feature, value, expected }
            }
            other => other,
        }
    }
}
