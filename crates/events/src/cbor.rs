//! Decoding CBOR into serde types: cbor4ii's slice decoder, made to accept everything
//! ciborium (which encodes every message) writes, with a nesting bound for hostile bytes.
//!
//! ciborium writes an `f64` in the shortest form that keeps its value: half, single or
//! double precision. cbor4ii reads a typed `f64` only from a double, so [`Lenient`] routes
//! every float field through cbor4ii's `deserialize_any`, which reads all three widths (the
//! conversions to `f64` are exact: the values are the ones ciborium decodes). Decoding the
//! pipeline's messages this way takes about half the time ciborium's reader does.

use std::fmt;

use cbor4ii::core::dec::{Read, Reference};
use cbor4ii::core::utils::SliceReader;
use serde::de::{self, DeserializeSeed, Deserializer, Visitor};

/// Nesting steps allowed by [`from_slice`]. cbor4ii counts a step for every array, map,
/// present option and struct, and two for a value of unknown type (a `serde_json::Value`
/// level), so this allows the 64 levels ciborium was given and bounds the stack.
const MAX_STEPS: usize = 128;

/// Decodes one CBOR value of type `T` from `bytes` (bytes after it are ignored, as
/// ciborium's reader does). Never panics, whatever the bytes.
///
/// # Errors
/// What is wrong with the bytes, in words.
pub fn from_slice<'de, T: de::Deserialize<'de>>(bytes: &'de [u8]) -> Result<T, String> {
    let reader = BoundedSlice {
        inner: SliceReader::new(bytes),
        steps_left: MAX_STEPS,
    };
    let mut deserializer = cbor4ii::serde::Deserializer::new(reader);
    T::deserialize(Lenient(&mut deserializer)).map_err(describe)
}

/// A slice reader with this crate's nesting bound (cbor4ii's own allows 256 steps).
struct BoundedSlice<'a> {
    inner: SliceReader<'a>,
    steps_left: usize,
}

impl<'de> Read<'de> for BoundedSlice<'de> {
    type Error = std::convert::Infallible;

    fn fill<'short>(&'short mut self, want: usize) -> Result<Reference<'de, 'short>, Self::Error> {
        self.inner.fill(want)
    }

    fn advance(&mut self, n: usize) {
        self.inner.advance(n);
    }

    fn step_in(&mut self) -> bool {
        match self.steps_left.checked_sub(1) {
            Some(left) => {
                self.steps_left = left;
                true
            }
            None => false,
        }
    }

    fn step_out(&mut self) {
        self.steps_left += 1;
    }
}

type Cbor4iiError = cbor4ii::serde::DecodeError<std::convert::Infallible>;

/// cbor4ii's errors print as debug text; these are the words for the ones bad bytes give.
fn describe(error: Cbor4iiError) -> String {
    use cbor4ii::core::dec::Error as Core;
    match error {
        cbor4ii::serde::DecodeError::Custom(message) => message.into(),
        cbor4ii::serde::DecodeError::Core(core) => match core {
            Core::Mismatch { name, found } => {
                format!("expected {name}, found the CBOR item starting with byte {found:#04x}")
            }
            Core::Unsupported { name, found } => {
                format!("unsupported CBOR item (byte {found:#04x}) where {name} was read")
            }
            Core::Eof { name, .. } => format!("the bytes end inside {name}"),
            Core::DepthOverflow { .. } => {
                format!("nested deeper than {} levels", MAX_STEPS / 2)
            }
            Core::RequireUtf8 { name } => format!("{name} is not valid UTF-8"),
            Core::RequireLength { name, found } => {
                format!("{name} has the wrong length ({found:?})")
            }
            Core::LengthOverflow { name, .. } => format!("{name} is longer than the bytes"),
            Core::CastOverflow { name } => format!("{name} is out of range"),
            other => format!("{other:?}"),
        },
    }
}

/// The `Deserializer` methods that take only a visitor: the inner deserializer's, with the
/// visitor wrapped.
macro_rules! forward_to_inner {
    ($($method:ident)*) => {
        $(
            fn $method<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, D::Error> {
                self.0.$method(Wrap(visitor))
            }
        )*
    };
}

/// The `Deserializer` methods that take arguments before the visitor: the same, forwarded.
macro_rules! forward_with_arguments {
    ($($method:ident($($arg:ident: $ty:ty),*);)*) => {
        $(
            fn $method<V: Visitor<'de>>(self, $($arg: $ty,)* visitor: V) -> Result<V::Value, D::Error> {
                self.0.$method($($arg,)* Wrap(visitor))
            }
        )*
    };
}

/// The `Visitor` methods that take one value: passed through unchanged.
macro_rules! forward_visits {
    ($($method:ident $ty:ty),* $(,)?) => {
        $(
            fn $method<E: de::Error>(self, v: $ty) -> Result<V::Value, E> {
                self.0.$method(v)
            }
        )*
    };
}

/// A deserializer that reads a float field with `deserialize_any` (so that half and single
/// precision are accepted) and passes itself on to every nested value.
struct Lenient<D>(D);

impl<'de, D: Deserializer<'de>> Deserializer<'de> for Lenient<D> {
    type Error = D::Error;

    fn deserialize_f32<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, D::Error> {
        self.0.deserialize_any(Wrap(visitor))
    }

    fn deserialize_f64<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, D::Error> {
        self.0.deserialize_any(Wrap(visitor))
    }

    forward_with_arguments! {
        deserialize_unit_struct(name: &'static str);
        deserialize_newtype_struct(name: &'static str);
        deserialize_tuple(len: usize);
        deserialize_tuple_struct(name: &'static str, len: usize);
        deserialize_struct(name: &'static str, fields: &'static [&'static str]);
        deserialize_enum(name: &'static str, variants: &'static [&'static str]);
    }

    fn is_human_readable(&self) -> bool {
        self.0.is_human_readable()
    }

    forward_to_inner! {
        deserialize_any deserialize_bool deserialize_i8 deserialize_i16 deserialize_i32
        deserialize_i64 deserialize_i128 deserialize_u8 deserialize_u16 deserialize_u32
        deserialize_u64 deserialize_u128 deserialize_char deserialize_str deserialize_string
        deserialize_bytes deserialize_byte_buf deserialize_option deserialize_unit
        deserialize_seq deserialize_map deserialize_identifier deserialize_ignored_any
    }
}

/// A visitor, seed or access whose nested deserializers are made [`Lenient`].
struct Wrap<T>(T);

impl<'de, V: Visitor<'de>> Visitor<'de> for Wrap<V> {
    type Value = V::Value;

    fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
        self.0.expecting(f)
    }

    fn visit_some<D: Deserializer<'de>>(self, d: D) -> Result<V::Value, D::Error> {
        self.0.visit_some(Lenient(d))
    }

    fn visit_newtype_struct<D: Deserializer<'de>>(self, d: D) -> Result<V::Value, D::Error> {
        self.0.visit_newtype_struct(Lenient(d))
    }

    fn visit_seq<A: de::SeqAccess<'de>>(self, seq: A) -> Result<V::Value, A::Error> {
        self.0.visit_seq(Wrap(seq))
    }

    fn visit_map<A: de::MapAccess<'de>>(self, map: A) -> Result<V::Value, A::Error> {
        self.0.visit_map(Wrap(map))
    }

    fn visit_enum<A: de::EnumAccess<'de>>(self, data: A) -> Result<V::Value, A::Error> {
        self.0.visit_enum(Wrap(data))
    }

    forward_visits! {
        visit_bool bool, visit_i8 i8, visit_i16 i16, visit_i32 i32, visit_i64 i64,
        visit_i128 i128, visit_u8 u8, visit_u16 u16, visit_u32 u32, visit_u64 u64,
        visit_u128 u128, visit_f32 f32, visit_f64 f64, visit_char char, visit_string String,
        visit_byte_buf Vec<u8>, visit_str &str, visit_bytes &[u8],
        visit_borrowed_str &'de str, visit_borrowed_bytes &'de [u8]
    }

    fn visit_none<E: de::Error>(self) -> Result<V::Value, E> {
        self.0.visit_none()
    }

    fn visit_unit<E: de::Error>(self) -> Result<V::Value, E> {
        self.0.visit_unit()
    }
}

impl<'de, S: DeserializeSeed<'de>> DeserializeSeed<'de> for Wrap<S> {
    type Value = S::Value;

    fn deserialize<D: Deserializer<'de>>(self, d: D) -> Result<S::Value, D::Error> {
        self.0.deserialize(Lenient(d))
    }
}

impl<'de, A: de::SeqAccess<'de>> de::SeqAccess<'de> for Wrap<A> {
    type Error = A::Error;

    fn next_element_seed<T: DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, A::Error> {
        self.0.next_element_seed(Wrap(seed))
    }

    fn size_hint(&self) -> Option<usize> {
        self.0.size_hint()
    }
}

impl<'de, A: de::MapAccess<'de>> de::MapAccess<'de> for Wrap<A> {
    type Error = A::Error;

    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, A::Error> {
        self.0.next_key_seed(Wrap(seed))
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, A::Error> {
        self.0.next_value_seed(Wrap(seed))
    }

    fn size_hint(&self) -> Option<usize> {
        self.0.size_hint()
    }
}

impl<'de, A: de::EnumAccess<'de>> de::EnumAccess<'de> for Wrap<A> {
    type Error = A::Error;
    type Variant = Wrap<A::Variant>;

    fn variant_seed<V: DeserializeSeed<'de>>(
        self,
        seed: V,
    ) -> Result<(V::Value, Wrap<A::Variant>), A::Error> {
        self.0
            .variant_seed(Wrap(seed))
            .map(|(value, variant)| (value, Wrap(variant)))
    }
}

impl<'de, A: de::VariantAccess<'de>> de::VariantAccess<'de> for Wrap<A> {
    type Error = A::Error;

    fn unit_variant(self) -> Result<(), A::Error> {
        self.0.unit_variant()
    }

    fn newtype_variant_seed<T: DeserializeSeed<'de>>(self, seed: T) -> Result<T::Value, A::Error> {
        self.0.newtype_variant_seed(Wrap(seed))
    }

    fn tuple_variant<V: Visitor<'de>>(self, len: usize, visitor: V) -> Result<V::Value, A::Error> {
        self.0.tuple_variant(len, Wrap(visitor))
    }

    fn struct_variant<V: Visitor<'de>>(
        self,
        fields: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, A::Error> {
        self.0.struct_variant(fields, Wrap(visitor))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn ciborium_bytes<T: serde::Serialize>(value: &T) -> Vec<u8> {
        let mut out = Vec::new();
        ciborium::into_writer(value, &mut out).unwrap();
        out
    }

    #[test]
    fn floats_of_every_width_ciborium_writes_are_read() {
        // 1.5 is written as a half, 0.1f32 widened as a single, 0.1 as a double.
        for x in [
            1.5,
            f64::from(0.1f32),
            0.1,
            -0.0,
            f64::INFINITY,
            65504.0,
            1e300,
        ] {
            let bytes = ciborium_bytes(&x);
            assert_eq!(from_slice::<f64>(&bytes).unwrap().to_bits(), x.to_bits());
            let json: serde_json::Value = from_slice(&bytes).unwrap();
            let theirs: serde_json::Value = ciborium_decoded(&bytes).unwrap();
            assert_eq!(json, theirs);
        }
        assert!(
            from_slice::<f64>(&ciborium_bytes(&f64::NAN))
                .unwrap()
                .is_nan()
        );
    }

    #[test]
    fn deep_nesting_is_an_error_not_a_stack_overflow() {
        for start in [0x81u8, 0x9f, 0xa1, 0xbf, 0xd8] {
            let bytes = vec![start; 200_000];
            let error = from_slice::<serde_json::Value>(&bytes).unwrap_err();
            assert!(!error.is_empty());
            assert!(from_slice::<de::IgnoredAny>(&bytes).is_err());
            assert!(from_slice::<Vec<Option<Vec<f64>>>>(&bytes).is_err());
        }
        let nested = (0..80).fold(serde_json::json!(1), |v, _| serde_json::json!([v]));
        let error = from_slice::<serde_json::Value>(&ciborium_bytes(&nested)).unwrap_err();
        assert!(error.contains("nested deeper than 64 levels"), "{error}");
        let shallow = (0..40).fold(serde_json::json!(1), |v, _| serde_json::json!([v]));
        assert_eq!(
            from_slice::<serde_json::Value>(&ciborium_bytes(&shallow)).unwrap(),
            shallow
        );
    }

    #[test]
    fn errors_say_what_is_wrong() {
        let missing = from_slice::<crate::Tick>(&ciborium_bytes(&serde_json::json!({})));
        assert_eq!(missing.unwrap_err(), "missing field `now_ms`");
        let wrong = from_slice::<crate::Tick>(&ciborium_bytes(&serde_json::json!({"now_ms": "x"})));
        assert!(wrong.unwrap_err().starts_with("expected u64"));
        let cut = ciborium_bytes(&serde_json::json!({"now_ms": 1_000_000}));
        let error = from_slice::<crate::Tick>(&cut[..cut.len() - 1]).unwrap_err();
        assert!(error.starts_with("the bytes end inside"), "{error}");
    }

    /// JSON-like values: what the station's documents hold.
    fn json_value() -> impl Strategy<Value = serde_json::Value> {
        let leaf = prop_oneof![
            Just(serde_json::Value::Null),
            any::<bool>().prop_map(serde_json::Value::from),
            any::<i64>().prop_map(serde_json::Value::from),
            any::<u64>().prop_map(serde_json::Value::from),
            prop_oneof![
                any::<f64>(),
                any::<f32>().prop_map(f64::from),
                (-2048i32..2048).prop_map(|i| f64::from(i) / 8.0),
            ]
            .prop_filter("JSON has no NaN or infinity", |x| x.is_finite())
            .prop_map(serde_json::Value::from),
            ".{0,12}".prop_map(serde_json::Value::from),
        ];
        leaf.prop_recursive(5, 48, 6, |inner| {
            prop_oneof![
                prop::collection::vec(inner.clone(), 0..6).prop_map(serde_json::Value::Array),
                prop::collection::btree_map(".{0,6}", inner, 0..6)
                    .prop_map(|m| serde_json::Value::Object(m.into_iter().collect())),
            ]
        })
    }

    fn ciborium_decoded<T: de::DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
        ciborium::de::from_reader(bytes).map_err(|e| e.to_string())
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 1000, ..ProptestConfig::default() })]

        #[test]
        fn both_decoders_read_ciborium_values_alike(value in json_value()) {
            let bytes = ciborium_bytes(&value);
            let ours: serde_json::Value = from_slice(&bytes).unwrap();
            let theirs: serde_json::Value = ciborium_decoded(&bytes).unwrap();
            prop_assert_eq!(&ours, &theirs);
            prop_assert_eq!(ours, value);
        }

        #[test]
        fn typed_floats_and_options_read_alike(
            values in prop::collection::vec((any::<f64>(), any::<f32>(), any::<Option<u32>>()), 0..20),
        ) {
            let bytes = ciborium_bytes(&values);
            let ours: Vec<(f64, f32, Option<u32>)> = from_slice(&bytes).unwrap();
            let theirs: Vec<(f64, f32, Option<u32>)> = ciborium_decoded(&bytes).unwrap();
            let bits = |v: &[(f64, f32, Option<u32>)]| {
                v.iter().map(|(a, b, c)| (a.to_bits(), b.to_bits(), *c)).collect::<Vec<_>>()
            };
            prop_assert_eq!(bits(&ours), bits(&theirs));
            let same = |a: f64, b: f64| a == b || (a.is_nan() && b.is_nan());
            for ((a, b, c), (x, y, z)) in ours.iter().zip(&values) {
                prop_assert!(same(*a, *x) && same(f64::from(*b), f64::from(*y)) && c == z);
            }
            prop_assert_eq!(ours.len(), values.len());
        }

        #[test]
        fn garbage_never_panics(bytes in prop::collection::vec(any::<u8>(), 0..256)) {
            let _ = from_slice::<serde_json::Value>(&bytes);
            let _ = from_slice::<crate::EvalResult>(&bytes);
            let _ = from_slice::<crate::PerturbationBatch>(&bytes);
        }
    }
}
