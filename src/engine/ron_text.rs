//! RON as perimpact reads it, in scene files and in every registered type's parameter text,
//! and the typed parameters of registered types (materials, damage laws, probes, stage
//! plugins): how their text is read and checked, and how a problem with it is named.

/// `Option` fields take a plain value (`time_step: 1e-7`), not `Some(1e-7)`.
pub fn ron_options() -> ron::Options {
    ron::Options::default().with_default_extension(ron::extensions::Extensions::IMPLICIT_SOME)
}

/// Reads `text` as a `T` with `ron_options`; a value of the wrong type also names the field it
/// is in (`field 'bodies[0].spacing': Expected float`), the path serde_path_to_error tracks.
pub fn from_str_naming_fields<'a, T: serde::Deserialize<'a>>(text: &'a str) -> ron::error::SpannedResult<T> {
    let mut de = ron::Deserializer::from_str_with_options(text, &ron_options())?;
    let value = serde_path_to_error::deserialize(&mut de).map_err(|e| {
        let path = e.path().to_string();
        let mut spanned = de.span_error(e.into_inner());
        if path != "." && !path.is_empty() {
            spanned.code = ron::Error::Message(format!("field '{path}': {}", spanned.code));
        }
        spanned
    })?;
    de.end().map_err(|e| de.span_error(e))?;
    Ok(value)
}

/// A problem with the parameters of a material or a registered extension, naming the field
/// where there is one.
#[derive(Debug, Clone, PartialEq)]
pub struct MaterialError {
    pub field: Option<String>,
    pub message: String,
}

impl MaterialError {
    pub fn field(field: &str, message: impl Into<String>) -> Self {
        Self { field: Some(field.to_string()), message: message.into() }
    }

    pub fn general(message: impl Into<String>) -> Self {
        Self { field: None, message: message.into() }
    }
}

/// Why the parameter text of a registered type was refused.
#[derive(Debug, Clone)]
pub enum ParseFailure {
    /// Not valid RON for the model (position relative to the parameter text).
    Syntax(ron::error::SpannedError),
    /// Valid RON, out-of-range values.
    Invalid(MaterialError),
}

pub type ValidateFn<M> = fn(&M) -> Result<(), MaterialError>;

/// A registered type's parameter text, read and checked, in the generic form scenes hold.
pub fn parse_with<M: serde::Serialize + serde::de::DeserializeOwned>(
    text: &str,
    validate: ValidateFn<M>,
) -> Result<serde_json::Value, ParseFailure> {
    let params: M = ron_options().from_str(text).map_err(ParseFailure::Syntax)?;
    // Checked before the JSON form is made, which cannot hold NaN or infinities.
    validate(&params).map_err(ParseFailure::Invalid)?;
    serde_json::to_value(&params).map_err(|e| ParseFailure::Invalid(MaterialError::general(e.to_string())))
}

/// The typed parameters back from the generic form, checked again.
pub fn typed_with<M: serde::de::DeserializeOwned>(
    value: &serde_json::Value,
    validate: ValidateFn<M>,
) -> Result<M, MaterialError> {
    let params: M = serde_json::from_value(value.clone()).map_err(|e| MaterialError::general(e.to_string()))?;
    validate(&params)?;
    Ok(params)
}
