//! What a scene section's own type finds wrong with its fields. Each plugin's section type
//! checks itself (`WallSpec::check`, `ContactSpec::check`, ...) and names the field by its path
//! inside the section; the scene check adds where the section is (`wall 'floor' (walls[0])`)
//! and the file, and checks what one section says of another (a probe's wall, a body's name).

/// One field of a section and what is wrong with it.
#[derive(Debug, Clone, PartialEq)]
pub struct FieldProblem {
    /// The path inside the section: `restitution`, `motion.velocity`.
    pub field: String,
    pub message: String,
}

impl FieldProblem {
    pub fn new(field: impl Into<String>, message: impl Into<String>) -> Self {
        Self { field: field.into(), message: message.into() }
    }

    /// The same problem seen from the section that holds this one: `motion` + `velocity`
    /// gives `motion.velocity`.
    pub fn under(self, parent: &str) -> Self {
        Self { field: format!("{parent}.{}", self.field), message: self.message }
    }
}

/// A section's own check: the first problem it finds, or none.
pub type FieldCheck = Result<(), FieldProblem>;

/// The problem `message` at `field`, as a failed check.
pub fn fail(field: impl Into<String>, message: impl Into<String>) -> FieldCheck {
    Err(FieldProblem::new(field, message))
}

/// A positive, finite number (a length, a time, a mass).
pub fn positive(x: f64) -> bool {
    x > 0.0 && x.is_finite()
}

/// Names that become file names or CSV columns: no separators, no `..`.
pub fn valid_name(name: &str) -> bool {
    name.starts_with(|c: char| c.is_ascii_alphanumeric())
        && name.chars().all(|c| c.is_ascii_alphanumeric() || "_-.".contains(c))
        && !name.contains("..")
}

/// A finite, non-zero direction.
pub fn direction(field: &str, v: glam::DVec3) -> FieldCheck {
    if v.is_finite() && v.length() > 0.0 { Ok(()) } else { fail(field, "must be finite and non-zero") }
}

/// A finite point or velocity.
pub fn finite(field: &str, v: glam::DVec3) -> FieldCheck {
    if v.is_finite() { Ok(()) } else { fail(field, "must be finite") }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_nested_field_reads_from_the_outer_section() {
        let problem = FieldProblem::new("velocity", "must be finite").under("motion");
        assert_eq!(problem.field, "motion.velocity");
        assert_eq!(problem.message, "must be finite");
    }

    #[test]
    fn names_that_would_escape_a_folder_are_refused() {
        assert!(valid_name("plate_0.5mm"));
        for bad in ["", "../x", "a/b", "a..b", "_x", "a b"] {
            assert!(!valid_name(bad), "{bad:?}");
        }
    }
}
