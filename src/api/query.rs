//! Query parameters as typed structs: one extractor, [`Query<T>`], reads the query string into
//! any `T: Deserialize` (`#[serde(deny_unknown_fields)]`) and answers a bad, unknown or missing
//! parameter with a problem+json 400 whose `errors[0].field` names it. The value types here
//! ([`Finite`], [`Positive`], [`Int`], [`Flag`], [`OneOf`]) carry the rule and its message, so a
//! route's struct says what it accepts and the handler gets values already checked.
//!
//! A parameter given twice keeps its last value (as a map of the query would).

use std::fmt;

use axum::extract::FromRequestParts;
use axum::http::request::Parts;
use serde::de::{self, DeserializeOwned, DeserializeSeed, IntoDeserializer, MapAccess, Visitor};
use serde::{Deserialize, Deserializer};

use super::error::ApiError;

/// The query string of a request, read into `T`; a 400 naming the parameter otherwise.
#[derive(Debug, Clone, Copy, Default)]
pub struct Query<T>(pub T);

impl<T: DeserializeOwned, S: Send + Sync> FromRequestParts<S> for Query<T> {
    type Rejection = ApiError;

    async fn from_request_parts(parts: &mut Parts, _state: &S) -> Result<Self, ApiError> {
        parse(parts.uri.query().unwrap_or("")).map(Query)
    }
}

/// Read a raw query string (without `?`) into `T`.
pub fn parse<T: DeserializeOwned>(raw: &str) -> Result<T, ApiError> {
    let all = pairs_of(raw)?;
    let mut pairs: Vec<(String, String)> = Vec::with_capacity(all.len());
    for (k, v) in all {
        match pairs.iter_mut().find(|(seen, _)| *seen == k) {
            Some(pair) => pair.1 = v,
            None => pairs.push((k, v)),
        }
    }
    T::deserialize(Pairs {
        rest: pairs.into_iter(),
        key: String::new(),
        value: None,
    })
    .map_err(|e| ApiError::parameter(e.field.as_deref().unwrap_or("query"), e.message))
}

/// A raw query string's `(name, value)` pairs, in order.
fn pairs_of(raw: &str) -> Result<Vec<(String, String)>, ApiError> {
    Ok(axum::extract::Query::<Vec<(String, String)>>::try_from_uri(
        &format!("/?{raw}")
            .parse()
            .map_err(|e| ApiError::parameter("query", format!("malformed query: {e}")))?,
    )
    .map_err(|e| ApiError::parameter("query", e.body_text()))?
    .0)
}

/// The query parameters an operation documents (`in: query`): the only ones it is served
/// with ([`only_documented`]), so the document and the server cannot disagree about them.
pub fn documented(operation: &utoipa::openapi::path::Operation) -> Vec<String> {
    operation
        .parameters
        .iter()
        .flatten()
        .filter_map(|p| match p {
            utoipa::openapi::RefOr::T(p)
                if p.parameter_in == utoipa::openapi::path::ParameterIn::Query =>
            {
                Some(p.name.clone())
            }
            _ => None,
        })
        .collect()
}

/// Refuse the first parameter of `raw` that is not in `known`, naming it (400): every route
/// is served behind this check (`api::router`), whatever its handler reads.
pub fn only_documented(raw: &str, known: &[String]) -> Result<(), ApiError> {
    match pairs_of(raw)?
        .into_iter()
        .find(|(name, _)| !known.iter().any(|k| k == name))
    {
        Some((name, _)) => Err(ApiError::parameter(
            &name,
            unknown(&known.iter().map(String::as_str).collect::<Vec<_>>()),
        )),
        None => Ok(()),
    }
}

/// The message of an unknown parameter, listing those the route takes.
pub fn unknown(expected: &[&str]) -> String {
    if expected.is_empty() {
        "unknown parameter; this route takes no query parameters".to_string()
    } else {
        format!("unknown parameter; expected one of {}", expected.join(", "))
    }
}

/// The query of a route that takes no parameters: any parameter is refused, naming it.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NoParams {}

/// A problem with one parameter, while reading (the field is filled in where it is known).
#[derive(Debug)]
pub struct ParamError {
    field: Option<String>,
    message: String,
}

impl fmt::Display for ParamError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for ParamError {}

impl de::Error for ParamError {
    fn custom<M: fmt::Display>(msg: M) -> Self {
        ParamError {
            field: None,
            message: msg.to_string(),
        }
    }

    fn unknown_field(field: &str, expected: &'static [&'static str]) -> Self {
        ParamError {
            field: Some(field.to_string()),
            message: unknown(expected),
        }
    }

    fn missing_field(field: &'static str) -> Self {
        ParamError {
            field: Some(field.to_string()),
            message: "required".into(),
        }
    }
}

/// The query's pairs as a map, each value's error tagged with its parameter's name.
struct Pairs {
    rest: std::vec::IntoIter<(String, String)>,
    key: String,
    value: Option<String>,
}

impl<'de> Deserializer<'de> for Pairs {
    type Error = ParamError;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, ParamError> {
        visitor.visit_map(self)
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf
        option unit unit_struct newtype_struct seq tuple tuple_struct map struct enum
        identifier ignored_any
    }
}

impl<'de> MapAccess<'de> for Pairs {
    type Error = ParamError;

    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, ParamError> {
        let Some((key, value)) = self.rest.next() else {
            return Ok(None);
        };
        self.key = key;
        self.value = Some(value);
        seed.deserialize(Text(self.key.clone())).map(Some)
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(
        &mut self,
        seed: V,
    ) -> Result<V::Value, ParamError> {
        let value = self.value.take().unwrap_or_default();
        seed.deserialize(Text(value)).map_err(|e| ParamError {
            field: Some(e.field.unwrap_or_else(|| self.key.clone())),
            message: e.message,
        })
    }
}

/// One parameter's text: a string to whatever asks, `Some` to an `Option`.
struct Text(String);

impl<'de> Deserializer<'de> for Text {
    type Error = ParamError;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, ParamError> {
        visitor.visit_string(self.0)
    }

    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, ParamError> {
        visitor.visit_some(self)
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, ParamError> {
        visitor.visit_enum(self.0.into_deserializer())
    }

    serde::forward_to_deserialize_any! {
        bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf
        unit unit_struct newtype_struct seq tuple tuple_struct map struct
        identifier ignored_any
    }
}

/// A parameter's text, with the rule it broke.
fn refuse<E: de::Error>(text: &str, rule: impl fmt::Display) -> E {
    E::custom(format!("{text:?} is not {rule}"))
}

/// A finite number.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Finite(pub f64);

impl<'de> Deserialize<'de> for Finite {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        match text.parse::<f64>() {
            Ok(x) if x.is_finite() => Ok(Finite(x)),
            _ => Err(refuse(&text, "a finite number")),
        }
    }
}

/// A finite number above zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Positive(pub f64);

impl<'de> Deserialize<'de> for Positive {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        match text.parse::<f64>() {
            Ok(x) if x.is_finite() && x > 0.0 => Ok(Positive(x)),
            _ => Err(refuse(&text, "a positive number")),
        }
    }
}

/// An integer in `[LO, HI]` (`HI = i64::MAX`: no upper bound).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Int<const LO: i64, const HI: i64>(pub i64);

impl<const LO: i64, const HI: i64> Int<LO, HI> {
    /// The value as a count (the bounds of every use are non-negative).
    pub fn count(self) -> usize {
        usize::try_from(self.0).unwrap_or(0)
    }
}

impl<'de, const LO: i64, const HI: i64> Deserialize<'de> for Int<LO, HI> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        match text.parse::<i64>() {
            Ok(n) if (LO..=HI).contains(&n) => Ok(Int(n)),
            _ if HI == i64::MAX => Err(refuse(&text, format_args!("an integer ≥ {LO}"))),
            _ => Err(refuse(&text, format_args!("an integer in [{LO}, {HI}]"))),
        }
    }
}

/// `true`/`1` or `false`/`0`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Flag(pub bool);

impl<'de> Deserialize<'de> for Flag {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        match text.as_str() {
            "true" | "1" => Ok(Flag(true)),
            "false" | "0" => Ok(Flag(false)),
            _ => Err(refuse(&text, "true or false")),
        }
    }
}

/// A value named by one of a few words (a format, a quantity, a status).
pub trait Choice: Sized {
    /// The words, in the order the error message lists them.
    const NAMES: &'static [&'static str];
    /// The value a word names.
    fn choose(word: &str) -> Option<Self>;
}

/// One of the words of `T` ([`Choice`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct OneOf<T>(pub T);

impl<'de, T: Choice> Deserialize<'de> for OneOf<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        T::choose(&text)
            .map(OneOf)
            .ok_or_else(|| refuse(&text, alternatives(T::NAMES)))
    }
}

/// "a or b", "a, b or c".
fn alternatives(names: &[&str]) -> String {
    match names.split_last() {
        Some((last, [])) => (*last).to_string(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
        None => String::new(),
    }
}

// The schemas of the value types, from the same constants that check them: a route's
// parameters are documented by deriving `utoipa::IntoParams` on its query struct (each field
// `#[param(inline)]`), so the document states what [`parse`] accepts.

fn scalar(t: utoipa::openapi::schema::Type) -> utoipa::openapi::schema::ObjectBuilder {
    utoipa::openapi::schema::ObjectBuilder::new().schema_type(t)
}

impl utoipa::PartialSchema for Finite {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        scalar(utoipa::openapi::schema::Type::Number)
            .format(Some(utoipa::openapi::SchemaFormat::KnownFormat(
                utoipa::openapi::KnownFormat::Double,
            )))
            .into()
    }
}
impl utoipa::ToSchema for Finite {}

impl utoipa::PartialSchema for Positive {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        scalar(utoipa::openapi::schema::Type::Number)
            .format(Some(utoipa::openapi::SchemaFormat::KnownFormat(
                utoipa::openapi::KnownFormat::Double,
            )))
            .exclusive_minimum(Some(0.0))
            .into()
    }
}
impl utoipa::ToSchema for Positive {}

impl<const LO: i64, const HI: i64> utoipa::PartialSchema for Int<LO, HI> {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        let mut s = scalar(utoipa::openapi::schema::Type::Integer)
            .format(Some(utoipa::openapi::SchemaFormat::KnownFormat(
                utoipa::openapi::KnownFormat::Int64,
            )))
            .minimum(Some(LO));
        if HI != i64::MAX {
            s = s.maximum(Some(HI));
        }
        s.into()
    }
}
impl<const LO: i64, const HI: i64> utoipa::ToSchema for Int<LO, HI> {}

impl utoipa::PartialSchema for Flag {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        scalar(utoipa::openapi::schema::Type::Boolean).into()
    }
}
impl utoipa::ToSchema for Flag {}

impl<T: Choice> utoipa::PartialSchema for OneOf<T> {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        scalar(utoipa::openapi::schema::Type::String)
            .enum_values(Some(T::NAMES.iter().copied()))
            .into()
    }
}
impl<T: Choice> utoipa::ToSchema for OneOf<T> {}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Series {
        theta_deg: Option<Finite>,
        max_points: Option<Int<2, { i64::MAX }>>,
        rings: Option<Int<1, 400>>,
        dedup: Option<Flag>,
        tag: Option<String>,
        phi: Finite,
    }

    fn field_of(raw: &str) -> (String, String) {
        match parse::<Series>(raw) {
            Err(ApiError::InvalidParameter { field, message }) => (field, message),
            other => panic!("{raw}: {other:?}"),
        }
    }

    #[test]
    fn values_are_read_and_checked() {
        let s: Series =
            parse("phi=0.5&theta_deg=-45&max_points=2&rings=400&dedup=0&tag=a%20b").unwrap();
        assert_eq!(s.phi, Finite(0.5));
        assert_eq!(s.theta_deg, Some(Finite(-45.0)));
        assert_eq!(s.max_points.map(Int::count), Some(2));
        assert_eq!(s.rings, Some(Int(400)));
        assert_eq!(s.dedup, Some(Flag(false)));
        assert_eq!(s.tag.as_deref(), Some("a b"));
        // Absent optional parameters are None; the last of a repeated one counts.
        let s: Series = parse("phi=1&phi=2").unwrap();
        assert_eq!((s.phi, s.theta_deg, s.tag), (Finite(2.0), None, None));
    }

    #[test]
    fn errors_name_the_parameter() {
        assert_eq!(field_of("theta_deg=1").0, "phi");
        assert_eq!(field_of("theta_deg=1").1, "required");
        assert_eq!(field_of("phi=nan").0, "phi");
        assert_eq!(
            field_of("phi=1&theta_deg=inf").1,
            "\"inf\" is not a finite number"
        );
        assert_eq!(
            field_of("phi=1&max_points=1").1,
            "\"1\" is not an integer ≥ 2"
        );
        assert_eq!(
            field_of("phi=1&rings=0").1,
            "\"0\" is not an integer in [1, 400]"
        );
        assert_eq!(field_of("phi=1&dedup=yes").0, "dedup");
        let (field, message) = field_of("phi=1&colour=red");
        assert_eq!(field, "colour");
        assert!(
            message.starts_with("unknown parameter; expected one of theta_deg,"),
            "{message}"
        );
    }

    #[test]
    fn alternatives_read_as_a_sentence() {
        assert_eq!(alternatives(&["csv"]), "csv");
        assert_eq!(alternatives(&["csv", "json"]), "csv or json");
        assert_eq!(
            alternatives(&["full", "upper", "lower"]),
            "full, upper or lower"
        );
    }
}
