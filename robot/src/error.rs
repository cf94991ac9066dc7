//! The crate's one error type: what is wrong with a robot file, or why an input cannot be
//! assembled yet. Every variant names the key or term, so a user fixes the line it points at.

/// A robot file that cannot be used, or inputs that cannot be assembled.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RobotError {
    /// The params file cannot be read or is not a ROS 2 params file.
    #[error("{0}")]
    File(String),
    /// A key the file must have.
    #[error("`{key}` is missing{hint}")]
    Missing {
        /// Dotted parameter name.
        key: String,
        /// What to write, with a leading space (may be empty).
        hint: String,
    },
    /// A key with a value of the wrong ROS type.
    #[error("`{key}` must be {expected}, found {found}")]
    WrongType {
        /// Dotted parameter name.
        key: String,
        /// The type wanted, e.g. `a string array`.
        expected: &'static str,
        /// The type given.
        found: &'static str,
    },
    /// A key that no term or output reads: a typo, or a key of another type of term.
    #[error("`{key}` is not a key of the robot file{hint}")]
    UnknownKey {
        /// Dotted parameter name.
        key: String,
        /// A guess at what was meant, with a leading separator (may be empty).
        hint: String,
    },
    /// A value outside what the key allows (an unknown `type`, a bad index, a zero length).
    #[error("`{key}`: {message}")]
    Invalid {
        /// Dotted parameter name.
        key: String,
        /// What is wrong and what is allowed.
        message: String,
    },
    /// The terms do not add up to what the policy takes or gives.
    #[error("the {part} terms give {found} values, the policy's {part} has {expected}: {terms}")]
    Size {
        /// `observation`, `achieved_goal`, `desired_goal` or `action` (the outputs).
        part: &'static str,
        /// The policy's size.
        expected: usize,
        /// The terms' total.
        found: usize,
        /// Each term with its width, `name (width)`, in order.
        terms: String,
    },
    /// A term whose source has not delivered what it needs (a topic never received, a joint
    /// missing from the JointState, a frame not connected in `/tf`).
    #[error("term `{term}`: {message}")]
    NotReady {
        /// The term's name.
        term: String,
        /// What is missing.
        message: String,
    },
    /// A term whose newest message is older than `robot.max_age`.
    #[error(
        "term `{term}`: its newest message is {age:.3} s old (robot.max_age is {max_age:.3} s)"
    )]
    Stale {
        /// The term's name.
        term: String,
        /// Age of its newest message, s.
        age: f64,
        /// The limit, s.
        max_age: f64,
    },
    /// An action of the wrong length, or with a value that is not finite, for the outputs.
    #[error("action: {0}")]
    Action(String),
}
