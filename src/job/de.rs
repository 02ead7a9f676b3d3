//! Hand-written serde for the schema values that take more than one JSON shape, so that
//! their errors say what is accepted instead of serde's "did not match any variant".

use std::fmt;

use serde::de::{self, MapAccess, SeqAccess, Visitor};
use serde::ser::SerializeMap;
use serde::{Deserialize, Deserializer, Serialize, Serializer};

use super::{ParticleCount, Preshear, Stiffness, ThetaList};

impl Serialize for Preshear {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Preshear::Steady => s.serialize_str("steady"),
            Preshear::Strain(strain) => {
                let mut map = s.serialize_map(Some(1))?;
                map.serialize_entry("strain", strain)?;
                map.end()
            }
        }
    }
}

impl<'de> Deserialize<'de> for Preshear {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct PreshearVisitor;
        impl<'de> Visitor<'de> for PreshearVisitor {
            type Value = Preshear;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(r#""steady" or {"strain": <number>}"#)
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Preshear, E> {
                if v == "steady" {
                    Ok(Preshear::Steady)
                } else {
                    Err(E::invalid_value(de::Unexpected::Str(v), &self))
                }
            }
            fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> Result<Preshear, A::Error> {
                let mut strain = None;
                while let Some(key) = map.next_key::<String>()? {
                    if key != "strain" {
                        return Err(de::Error::unknown_field(&key, &["strain"]));
                    }
                    if strain.is_some() {
                        return Err(de::Error::duplicate_field("strain"));
                    }
                    strain = Some(map.next_value::<f64>()?);
                }
                strain
                    .map(Preshear::Strain)
                    .ok_or_else(|| de::Error::missing_field("strain"))
            }
        }
        d.deserialize_any(PreshearVisitor)
    }
}

impl Serialize for ThetaList {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        self.0.serialize(s)
    }
}

impl<'de> Deserialize<'de> for ThetaList {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct ThetaVisitor;
        impl<'de> Visitor<'de> for ThetaVisitor {
            type Value = ThetaList;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("an angle in degrees or a list of angles")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<ThetaList, E> {
                Ok(ThetaList(vec![v]))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<ThetaList, E> {
                Ok(ThetaList(vec![v as f64]))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<ThetaList, E> {
                Ok(ThetaList(vec![v as f64]))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<ThetaList, A::Error> {
                let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(4096));
                while let Some(v) = seq.next_element::<f64>()? {
                    out.push(v);
                }
                Ok(ThetaList(out))
            }
        }
        d.deserialize_any(ThetaVisitor)
    }
}

impl utoipa::PartialSchema for Preshear {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, OneOfBuilder, SchemaType, Type};
        OneOfBuilder::new()
            .item(
                ObjectBuilder::new()
                    .schema_type(SchemaType::Type(Type::String))
                    .enum_values(Some(["steady"]))
                    .description(Some("the exact steady state of shear along e1")),
            )
            .item(
                ObjectBuilder::new()
                    .property(
                        "strain",
                        ObjectBuilder::new().schema_type(SchemaType::Type(Type::Number)),
                    )
                    .required("strain")
                    .additional_properties(Some(
                        utoipa::openapi::schema::AdditionalProperties::FreeForm(false),
                    ))
                    .description(Some("shear this strain along e1 from rest")),
            )
            .into()
    }
}

impl utoipa::ToSchema for Preshear {}

impl utoipa::PartialSchema for ThetaList {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{
            ArrayBuilder, ObjectBuilder, OneOfBuilder, SchemaType, Type,
        };
        // The range and the count are the table's (`super::limits`), added with the others.
        let angle = || ObjectBuilder::new().schema_type(SchemaType::Type(Type::Number));
        OneOfBuilder::new()
            .item(angle())
            .item(ArrayBuilder::new().items(angle()))
            .description(Some("rotation angle(s) in degrees"))
            .into()
    }
}

impl utoipa::ToSchema for ThetaList {}

impl Serialize for Stiffness {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Stiffness::Value(v) => s.serialize_f64(*v),
            Stiffness::Auto => s.serialize_str("auto"),
        }
    }
}

impl<'de> Deserialize<'de> for Stiffness {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct StiffnessVisitor;
        impl<'de> Visitor<'de> for StiffnessVisitor {
            type Value = Stiffness;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(r#"a stiffness (number) or "auto""#)
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Stiffness, E> {
                Ok(Stiffness::Value(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Stiffness, E> {
                Ok(Stiffness::Value(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Stiffness, E> {
                Ok(Stiffness::Value(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<Stiffness, E> {
                if v == "auto" {
                    Ok(Stiffness::Auto)
                } else {
                    Err(E::invalid_value(de::Unexpected::Str(v), &self))
                }
            }
        }
        d.deserialize_any(StiffnessVisitor)
    }
}

impl utoipa::PartialSchema for Stiffness {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, OneOfBuilder, SchemaType, Type};
        OneOfBuilder::new()
            .item(
                ObjectBuilder::new()
                    .schema_type(SchemaType::Type(Type::Number))
                    .description(Some("fixed stiffness, units F0/a")),
            )
            .item(
                ObjectBuilder::new()
                    .schema_type(SchemaType::Type(Type::String))
                    .enum_values(Some(["auto"]))
                    .description(Some("tuned during the run towards a 5 % overlap")),
            )
            .into()
    }
}

impl utoipa::ToSchema for Stiffness {}

impl Serialize for ParticleCount {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            ParticleCount::Fixed(n) => s.serialize_u64(*n as u64),
            ParticleCount::Auto => s.serialize_str("auto"),
        }
    }
}

impl<'de> Deserialize<'de> for ParticleCount {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct CountVisitor;
        impl<'de> Visitor<'de> for CountVisitor {
            type Value = ParticleCount;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(r#"a number of particles (whole number) or "auto""#)
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<ParticleCount, E> {
                usize::try_from(v)
                    .map(ParticleCount::Fixed)
                    .map_err(|_| E::invalid_value(de::Unexpected::Unsigned(v), &self))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<ParticleCount, E> {
                u64::try_from(v)
                    .map_err(|_| E::invalid_value(de::Unexpected::Signed(v), &self))
                    .and_then(|v| self.visit_u64(v))
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<ParticleCount, E> {
                Err(E::invalid_value(de::Unexpected::Float(v), &self))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<ParticleCount, E> {
                if v == "auto" {
                    Ok(ParticleCount::Auto)
                } else {
                    Err(E::invalid_value(de::Unexpected::Str(v), &self))
                }
            }
        }
        d.deserialize_any(CountVisitor)
    }
}

impl utoipa::PartialSchema for ParticleCount {
    fn schema() -> utoipa::openapi::RefOr<utoipa::openapi::schema::Schema> {
        use utoipa::openapi::schema::{ObjectBuilder, OneOfBuilder, SchemaType, Type};
        OneOfBuilder::new()
            .item(
                ObjectBuilder::new()
                    .schema_type(SchemaType::Type(Type::Integer))
                    .description(Some("number of particles")),
            )
            .item(
                ObjectBuilder::new()
                    .schema_type(SchemaType::Type(Type::String))
                    .enum_values(Some(["auto"]))
                    .description(Some(
                        "with a tolerance: n_start, then doubled while the finite-size shift exceeds it, up to max_n",
                    )),
            )
            .into()
    }
}

impl utoipa::ToSchema for ParticleCount {}
