//! Names defined once. Settings whose values are names (`mode = "adaptive"`) are enums declared
//! with [`named_enum!`], which generates the enum, its `ALL`/`NAMES` lists, `name`, `parse` and the
//! serde form (the name as a string). Records whose fields reach Python by name (info dicts, step
//! records, study columns) implement [`Fields`]: one field list, which the bindings loop over.

/// `"a" or "b"` for two names, `one of "a", "b", "c"` for more: the "expected" part of an error.
pub fn one_of(names: &[&str]) -> String {
    let quoted: Vec<String> = names.iter().map(|n| format!("{n:?}")).collect();
    match quoted.as_slice() {
        [a] => a.clone(),
        [a, b] => format!("{a} or {b}"),
        _ => format!("one of {}", quoted.join(", ")),
    }
}

/// Declares an enum whose values are read and written as names:
///
/// ```ignore
/// named_enum! {
///     /// Doc of the enum.
///     #[derive(Default)]
///     pub enum ChanceMode: "chance" {   // the setting's name, used in error messages
///         #[default]
///         Exact = "exact",
///         Paper = "paper",
///     }
/// }
/// ```
///
/// Generates `ALL` and `NAMES` (in declaration order), `FIELD`, `name()`, `parse()` (an error
/// names `FIELD`), `parse_as(field, s)` (an error names `field`), and `Serialize`/`Deserialize`
/// as the name.
macro_rules! named_enum {
    (
        $(#[$meta:meta])*
        $vis:vis enum $name:ident : $field:literal {
            $( $(#[$vmeta:meta])* $variant:ident = $text:literal ),+ $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        $vis enum $name {
            $( $(#[$vmeta])* $variant ),+
        }

        impl $name {
            /// Every value, in declaration order.
            pub const ALL: &'static [$name] = &[$($name::$variant),+];
            /// The name of every value, in the order of `ALL`.
            pub const NAMES: &'static [&'static str] = &[$($text),+];
            /// The setting this value is read from (named by errors of [`Self::parse`]).
            pub const FIELD: &'static str = $field;

            pub fn name(self) -> &'static str {
                match self {
                    $($name::$variant => $text),+
                }
            }

            /// The value named `s`; an error names [`Self::FIELD`].
            pub fn parse(s: &str) -> $crate::Result<Self> {
                Self::parse_as(Self::FIELD, s)
            }

            /// The value named `s`; an error names `field` (e.g. a keyword spelled otherwise).
            pub fn parse_as(field: &str, s: &str) -> $crate::Result<Self> {
                match s {
                    $($text => Ok($name::$variant),)+
                    _ => Err($crate::Error::param(
                        field,
                        format!("{s:?}"),
                        $crate::names::one_of(Self::NAMES),
                    )),
                }
            }
        }

        impl serde::Serialize for $name {
            fn serialize<S: serde::Serializer>(&self, s: S) -> ::std::result::Result<S::Ok, S::Error> {
                s.serialize_str(self.name())
            }
        }

        impl<'de> serde::Deserialize<'de> for $name {
            fn deserialize<D: serde::Deserializer<'de>>(d: D) -> ::std::result::Result<Self, D::Error> {
                let s = String::deserialize(d)?;
                Self::ALL
                    .iter()
                    .copied()
                    .find(|v| v.name() == s)
                    .ok_or_else(|| serde::de::Error::unknown_variant(&s, Self::NAMES))
            }
        }
    };
}
pub(crate) use named_enum;

/// One field's value, as the bindings convert it (float, bool or int).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    F64(f64),
    Bool(bool),
    Int(i64),
}

impl Value {
    /// The value as 64 bits, for columns that are reinterpreted by kind later: an f64's bits
    /// (NaN and ±∞ kept exactly), 0 / 1, an i64's two's complement.
    pub fn to_bits(self) -> u64 {
        match self {
            Value::F64(x) => x.to_bits(),
            Value::Bool(b) => u64::from(b),
            Value::Int(i) => i as u64,
        }
    }
    pub fn as_f64(self) -> f64 {
        match self {
            Value::F64(x) => x,
            Value::Bool(b) => f64::from(u8::from(b)),
            Value::Int(i) => i as f64,
        }
    }
    pub fn as_bool(self) -> bool {
        match self {
            Value::F64(x) => x != 0.0,
            Value::Bool(b) => b,
            Value::Int(i) => i != 0,
        }
    }
    pub fn as_i64(self) -> i64 {
        match self {
            Value::F64(x) => x as i64,
            Value::Bool(b) => i64::from(b),
            Value::Int(i) => i,
        }
    }
}

impl From<f64> for Value {
    fn from(x: f64) -> Self {
        Value::F64(x)
    }
}
impl From<bool> for Value {
    fn from(x: bool) -> Self {
        Value::Bool(x)
    }
}
impl From<i64> for Value {
    fn from(x: i64) -> Self {
        Value::Int(x)
    }
}
impl From<u32> for Value {
    fn from(x: u32) -> Self {
        Value::Int(x.into())
    }
}
impl From<u64> for Value {
    fn from(x: u64) -> Self {
        Value::Int(x as i64)
    }
}
impl From<usize> for Value {
    fn from(x: usize) -> Self {
        Value::Int(x as i64)
    }
}

/// A flat record whose fields reach Python by name: the one field list of a dict (an env's
/// `info`, a simulator step record, a study's trial). A field added here appears in every dict
/// and column built from the record, without touching the bindings.
pub trait Fields {
    /// Calls `f(name, value)` for every field, always in the same order.
    fn visit(&self, f: &mut impl FnMut(&'static str, Value));

    /// The field names, in order.
    fn names() -> Vec<&'static str>
    where
        Self: Default,
    {
        let mut out = Vec::new();
        Self::default().visit(&mut |name, _| out.push(name));
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    named_enum! {
        #[derive(Default)]
        enum Colour: "colour" {
            #[default]
            Red = "red",
            LightBlue = "light_blue",
            Green = "green",
        }
    }

    #[test]
    fn named_enums_round_trip_and_errors_name_the_field() {
        assert_eq!(Colour::NAMES, ["red", "light_blue", "green"]);
        for &c in Colour::ALL {
            assert_eq!(Colour::parse(c.name()).unwrap(), c);
        }
        assert_eq!(Colour::default(), Colour::Red);
        let e = Colour::parse("blue").unwrap_err().to_string();
        assert_eq!(
            e,
            "invalid value for `colour`: \"blue\" (expected one of \"red\", \"light_blue\", \"green\")"
        );
        let e = Colour::parse_as("paint", "blue").unwrap_err().to_string();
        assert!(e.starts_with("invalid value for `paint`"), "{e}");
    }

    #[test]
    fn named_enums_serialize_as_their_name() {
        #[derive(Debug, serde::Serialize, serde::Deserialize)]
        struct S {
            c: Colour,
        }
        let s: S = toml::from_str("c = \"light_blue\"").unwrap();
        assert_eq!(s.c, Colour::LightBlue);
        assert_eq!(toml::to_string(&s).unwrap().trim(), "c = \"light_blue\"");
        let e = toml::from_str::<S>("c = \"blue\"").unwrap_err().to_string();
        assert!(
            e.contains("unknown variant `blue`, expected one of `red`, `light_blue`, `green`"),
            "{e}"
        );
    }

    #[test]
    fn one_of_lists_two_names_with_or() {
        assert_eq!(one_of(&["a", "b"]), "\"a\" or \"b\"");
        assert_eq!(one_of(&["a"]), "\"a\"");
    }
}
