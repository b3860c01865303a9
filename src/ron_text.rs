//! RON as perimpact reads it, in scene files and in every registered type's parameter text.

/// `Option` fields take a plain value (`time_step: 1e-7`), not `Some(1e-7)`.
pub fn ron_options() -> ron::Options {
    ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
}
