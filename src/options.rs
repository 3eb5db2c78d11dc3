//! Named option values: the library's option types (refinement rules,
//! dataset formats, simulator presets) parse from their names with
//! [`std::str::FromStr`], so a front end needs no mirror types of its own.

/// An option type whose values have fixed names (e.g. `prior-mean`).
pub trait OptionValue: Copy + 'static {
    /// What the option is, for messages ("global rule").
    const OPTION: &'static str;
    /// Every value, in the order a listing shows them.
    const VALUES: &'static [Self];

    /// The value's name, as [`std::str::FromStr`] accepts it.
    fn value_name(&self) -> &'static str;

    /// The value named `s` (exact match), else a [`ParseOptionError`]
    /// listing the names.
    fn from_name(s: &str) -> Result<Self, ParseOptionError> {
        Self::VALUES
            .iter()
            .copied()
            .find(|v| v.value_name() == s)
            .ok_or_else(|| ParseOptionError {
                option: Self::OPTION,
                value: s.to_string(),
                expected: Self::VALUES.iter().map(|v| v.value_name()).collect(),
            })
    }
}

/// A string that names no value of an option, or a malformed option value.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("invalid {option} `{value}`: expected {}", expected.join(", "))]
pub struct ParseOptionError {
    /// What the option is ("global rule").
    pub option: &'static str,
    /// The string given.
    pub value: String,
    /// The accepted names, or a description of the accepted form.
    pub expected: Vec<&'static str>,
}

/// Implements [`OptionValue`] and [`std::str::FromStr`] for an enum of
/// unit variants: `option_values!(Type, "what", { Variant => "name", ... })`.
macro_rules! option_values {
    ($ty:ident, $what:literal, { $($variant:ident => $name:literal),+ $(,)? }) => {
        impl $crate::options::OptionValue for $ty {
            const OPTION: &'static str = $what;
            const VALUES: &'static [Self] = &[$($ty::$variant),+];

            fn value_name(&self) -> &'static str {
                match self {
                    $($ty::$variant => $name),+
                }
            }
        }

        impl ::std::str::FromStr for $ty {
            type Err = $crate::options::ParseOptionError;

            fn from_str(s: &str) -> Result<Self, Self::Err> {
                <Self as $crate::options::OptionValue>::from_name(s)
            }
        }
    };
}
pub(crate) use option_values;
