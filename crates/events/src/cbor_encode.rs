//! A CBOR encoder for the messages, byte for byte what `ciborium` writes for
//! the same value, in a fraction of its time.
//!
//! Encoding was the largest part of what recording adds to an in-process run
//! (the 200 KB plan result alone about 5 M instructions, after the last result,
//! when nothing else runs): `ciborium` builds a header value per item and
//! converts every `f64` to `f16` and `f32` to find its shortest exact form.
//! Here each item is written directly, and an `f64` that is not exactly an
//! `f32` (most of ours) skips the `f16` conversion, since every `f16` is an
//! `f32`. The rules are `ciborium`'s: minimal-length heads, definite lengths
//! where serde gives one, structs as maps keyed by field name, unit variants as
//! their name, other variants as a one-entry map, `None` and `()` as null. The
//! tests compare the bytes with `ciborium` for every event type. What this does
//! not write (`ciborium`'s tag types, 128-bit integers beyond 64 bits) is an
//! error, and the caller falls back to `ciborium`.

use serde::ser::{self, Serialize};

/// Why a value was not encoded here (the caller then uses `ciborium`).
#[derive(Debug)]
pub(crate) struct Unsupported(String);

impl std::fmt::Display for Unsupported {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Unsupported {}

impl ser::Error for Unsupported {
    fn custom<T: std::fmt::Display>(msg: T) -> Self {
        Unsupported(msg.to_string())
    }
}

/// Appends the CBOR encoding of `value` to `out`.
pub(crate) fn write<T: ?Sized + Serialize>(
    value: &T,
    out: &mut Vec<u8>,
) -> Result<(), Unsupported> {
    value.serialize(&mut Encoder(out))
}

const POSITIVE: u8 = 0;
const NEGATIVE: u8 = 1 << 5;
const BYTES: u8 = 2 << 5;
const TEXT: u8 = 3 << 5;
const ARRAY: u8 = 4 << 5;
const MAP: u8 = 5 << 5;
const OTHER: u8 = 7 << 5;
const FALSE: u8 = OTHER | 20;
const TRUE: u8 = OTHER | 21;
const NULL: u8 = OTHER | 22;
const INDEFINITE: u8 = 31;
const BREAK: u8 = OTHER | 31;

struct Encoder<'a>(&'a mut Vec<u8>);

impl Encoder<'_> {
    /// A head: major type `major` with argument `n`, in the fewest bytes.
    #[inline]
    fn head(&mut self, major: u8, n: u64) {
        let out = &mut *self.0;
        if n <= 23 {
            out.push(major | n as u8);
        } else if n <= u64::from(u8::MAX) {
            out.extend_from_slice(&[major | 24, n as u8]);
        } else if n <= u64::from(u16::MAX) {
            out.push(major | 25);
            out.extend_from_slice(&(n as u16).to_be_bytes());
        } else if n <= u64::from(u32::MAX) {
            out.push(major | 26);
            out.extend_from_slice(&(n as u32).to_be_bytes());
        } else {
            out.push(major | 27);
            out.extend_from_slice(&n.to_be_bytes());
        }
    }

    /// The head of a collection: definite when serde knows the length.
    #[inline]
    fn collection(&mut self, major: u8, len: Option<usize>) -> bool {
        match len {
            Some(n) => {
                self.head(major, n as u64);
                false
            }
            None => {
                self.0.push(major | INDEFINITE);
                true
            }
        }
    }

    #[inline]
    fn text(&mut self, v: &str) {
        self.head(TEXT, v.len() as u64);
        self.0.extend_from_slice(v.as_bytes());
    }

    /// The shortest of half, single and double precision that holds `v` exactly (the
    /// same bits), as `ciborium` chooses.
    #[inline]
    fn float(&mut self, v: f64) {
        let single = v as f32;
        if f64::from(single).to_bits() != v.to_bits() {
            // Not an f32, so not an f16 either (every f16 is an f32).
            self.0.push(OTHER | 27);
            self.0.extend_from_slice(&v.to_be_bytes());
            return;
        }
        let half = half::f16::from_f64(v);
        if f64::from(half).to_bits() == v.to_bits() {
            self.0.push(OTHER | 25);
            self.0.extend_from_slice(&half.to_be_bytes());
        } else {
            self.0.push(OTHER | 26);
            self.0.extend_from_slice(&single.to_be_bytes());
        }
    }

    fn signed(&mut self, v: i64) {
        if v < 0 {
            self.head(NEGATIVE, v as u64 ^ !0);
        } else {
            self.head(POSITIVE, v as u64);
        }
    }
}

/// `ciborium`'s names for its tag types, which this encoder leaves to it.
fn is_tag(name: &str) -> bool {
    name == "@@TAG@@"
}

/// A collection being written; `ending` when it needs a break (indefinite length).
struct Collection<'e, 'a> {
    encoder: &'e mut Encoder<'a>,
    ending: bool,
}

impl Collection<'_, '_> {
    fn finish(self) -> Result<(), Unsupported> {
        if self.ending {
            self.encoder.0.push(BREAK);
        }
        Ok(())
    }
}

impl<'e, 'a> ser::Serializer for &'e mut Encoder<'a> {
    type Ok = ();
    type Error = Unsupported;
    type SerializeSeq = Collection<'e, 'a>;
    type SerializeTuple = Collection<'e, 'a>;
    type SerializeTupleStruct = Collection<'e, 'a>;
    type SerializeTupleVariant = Collection<'e, 'a>;
    type SerializeMap = Collection<'e, 'a>;
    type SerializeStruct = Collection<'e, 'a>;
    type SerializeStructVariant = Collection<'e, 'a>;

    fn serialize_bool(self, v: bool) -> Result<(), Unsupported> {
        self.0.push(if v { TRUE } else { FALSE });
        Ok(())
    }

    fn serialize_i8(self, v: i8) -> Result<(), Unsupported> {
        self.signed(v.into());
        Ok(())
    }

    fn serialize_i16(self, v: i16) -> Result<(), Unsupported> {
        self.signed(v.into());
        Ok(())
    }

    fn serialize_i32(self, v: i32) -> Result<(), Unsupported> {
        self.signed(v.into());
        Ok(())
    }

    fn serialize_i64(self, v: i64) -> Result<(), Unsupported> {
        self.signed(v);
        Ok(())
    }

    fn serialize_i128(self, v: i128) -> Result<(), Unsupported> {
        let v = i64::try_from(v).map_err(|_| Unsupported("a 128-bit integer".into()))?;
        self.signed(v);
        Ok(())
    }

    fn serialize_u8(self, v: u8) -> Result<(), Unsupported> {
        self.head(POSITIVE, v.into());
        Ok(())
    }

    fn serialize_u16(self, v: u16) -> Result<(), Unsupported> {
        self.head(POSITIVE, v.into());
        Ok(())
    }

    fn serialize_u32(self, v: u32) -> Result<(), Unsupported> {
        self.head(POSITIVE, v.into());
        Ok(())
    }

    fn serialize_u64(self, v: u64) -> Result<(), Unsupported> {
        self.head(POSITIVE, v);
        Ok(())
    }

    fn serialize_u128(self, v: u128) -> Result<(), Unsupported> {
        let v = u64::try_from(v).map_err(|_| Unsupported("a 128-bit integer".into()))?;
        self.head(POSITIVE, v);
        Ok(())
    }

    fn serialize_f32(self, v: f32) -> Result<(), Unsupported> {
        self.float(v.into());
        Ok(())
    }

    fn serialize_f64(self, v: f64) -> Result<(), Unsupported> {
        self.float(v);
        Ok(())
    }

    fn serialize_char(self, v: char) -> Result<(), Unsupported> {
        self.text(v.encode_utf8(&mut [0; 4]));
        Ok(())
    }

    fn serialize_str(self, v: &str) -> Result<(), Unsupported> {
        self.text(v);
        Ok(())
    }

    fn serialize_bytes(self, v: &[u8]) -> Result<(), Unsupported> {
        self.head(BYTES, v.len() as u64);
        self.0.extend_from_slice(v);
        Ok(())
    }

    fn serialize_none(self) -> Result<(), Unsupported> {
        self.0.push(NULL);
        Ok(())
    }

    fn serialize_some<T: ?Sized + Serialize>(self, value: &T) -> Result<(), Unsupported> {
        value.serialize(self)
    }

    fn serialize_unit(self) -> Result<(), Unsupported> {
        self.0.push(NULL);
        Ok(())
    }

    fn serialize_unit_struct(self, _name: &'static str) -> Result<(), Unsupported> {
        self.0.push(NULL);
        Ok(())
    }

    fn serialize_unit_variant(
        self,
        _name: &'static str,
        _index: u32,
        variant: &'static str,
    ) -> Result<(), Unsupported> {
        self.text(variant);
        Ok(())
    }

    fn serialize_newtype_struct<T: ?Sized + Serialize>(
        self,
        _name: &'static str,
        value: &T,
    ) -> Result<(), Unsupported> {
        value.serialize(self)
    }

    fn serialize_newtype_variant<T: ?Sized + Serialize>(
        self,
        name: &'static str,
        _index: u32,
        variant: &'static str,
        value: &T,
    ) -> Result<(), Unsupported> {
        if is_tag(name) {
            return Err(Unsupported("a CBOR tag".into()));
        }
        self.head(MAP, 1);
        self.text(variant);
        value.serialize(self)
    }

    fn serialize_seq(self, len: Option<usize>) -> Result<Collection<'e, 'a>, Unsupported> {
        let ending = self.collection(ARRAY, len);
        Ok(Collection {
            encoder: self,
            ending,
        })
    }

    fn serialize_tuple(self, len: usize) -> Result<Collection<'e, 'a>, Unsupported> {
        self.serialize_seq(Some(len))
    }

    fn serialize_tuple_struct(
        self,
        _name: &'static str,
        len: usize,
    ) -> Result<Collection<'e, 'a>, Unsupported> {
        self.serialize_seq(Some(len))
    }

    fn serialize_tuple_variant(
        self,
        name: &'static str,
        _index: u32,
        variant: &'static str,
        len: usize,
    ) -> Result<Collection<'e, 'a>, Unsupported> {
        if is_tag(name) {
            return Err(Unsupported("a CBOR tag".into()));
        }
        self.head(MAP, 1);
        self.text(variant);
        self.serialize_seq(Some(len))
    }

    fn serialize_map(self, len: Option<usize>) -> Result<Collection<'e, 'a>, Unsupported> {
        let ending = self.collection(MAP, len);
        Ok(Collection {
            encoder: self,
            ending,
        })
    }

    fn serialize_struct(
        self,
        _name: &'static str,
        len: usize,
    ) -> Result<Collection<'e, 'a>, Unsupported> {
        self.serialize_map(Some(len))
    }

    fn serialize_struct_variant(
        self,
        _name: &'static str,
        _index: u32,
        variant: &'static str,
        len: usize,
    ) -> Result<Collection<'e, 'a>, Unsupported> {
        self.head(MAP, 1);
        self.text(variant);
        self.serialize_map(Some(len))
    }

    fn is_human_readable(&self) -> bool {
        false
    }
}

/// The element-wise collections (sequences, tuples, tuple structs and the array of a tuple
/// variant): each element in turn.
macro_rules! elements {
    ($($trait:ident :: $method:ident),*) => {$(
        impl ser::$trait for Collection<'_, '_> {
            type Ok = ();
            type Error = Unsupported;

            fn $method<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), Unsupported> {
                value.serialize(&mut *self.encoder)
            }

            fn end(self) -> Result<(), Unsupported> {
                self.finish()
            }
        }
    )*};
}

elements!(
    SerializeSeq::serialize_element,
    SerializeTuple::serialize_element,
    SerializeTupleStruct::serialize_field,
    SerializeTupleVariant::serialize_field
);

/// The keyed collections of structs and struct variants: each field name, then its value.
macro_rules! fields {
    ($($trait:ident),*) => {$(
        impl ser::$trait for Collection<'_, '_> {
            type Ok = ();
            type Error = Unsupported;

            fn serialize_field<T: ?Sized + Serialize>(
                &mut self,
                key: &'static str,
                value: &T,
            ) -> Result<(), Unsupported> {
                self.encoder.text(key);
                value.serialize(&mut *self.encoder)
            }

            fn end(self) -> Result<(), Unsupported> {
                self.finish()
            }
        }
    )*};
}

fields!(SerializeStruct, SerializeStructVariant);

impl ser::SerializeMap for Collection<'_, '_> {
    type Ok = ();
    type Error = Unsupported;

    fn serialize_key<T: ?Sized + Serialize>(&mut self, key: &T) -> Result<(), Unsupported> {
        key.serialize(&mut *self.encoder)
    }

    fn serialize_value<T: ?Sized + Serialize>(&mut self, value: &T) -> Result<(), Unsupported> {
        value.serialize(&mut *self.encoder)
    }

    fn end(self) -> Result<(), Unsupported> {
        self.finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn same_as_ciborium<T: Serialize + std::fmt::Debug>(value: &T) {
        let mut ours = Vec::new();
        write(value, &mut ours).unwrap_or_else(|e| panic!("{value:?}: {e}"));
        let mut theirs = Vec::new();
        ciborium::into_writer(value, &mut theirs).unwrap_or_else(|e| panic!("{value:?}: {e}"));
        assert_eq!(ours, theirs, "{value:?}");
    }

    #[test]
    fn floats_take_ciborium_s_shortest_exact_form() {
        let specials = [
            0.0,
            -0.0,
            1.0,
            -2.5,
            0.1,
            1.0 / 3.0,
            65504.0,
            65505.0,
            6.0e-8,
            5.960464477539063e-8,
            1e-300,
            f64::MAX,
            f64::MIN_POSITIVE,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            f64::from(f32::MAX),
            f64::from(f32::MIN_POSITIVE),
            16777217.0,
        ];
        for v in specials {
            same_as_ciborium(&v);
            same_as_ciborium(&(v as f32));
        }
        // A spread of bit patterns: every exponent, short and long mantissas.
        let mut bits: u64 = 0x9e37_79b9_7f4a_7c15;
        for _ in 0..20_000 {
            bits ^= bits << 13;
            bits ^= bits >> 7;
            bits ^= bits << 17;
            same_as_ciborium(&f64::from_bits(bits));
            same_as_ciborium(&f64::from_bits(bits & 0xffff_f000_0000_0000));
            same_as_ciborium(&f64::from_bits(bits & 0xfff0_0000_e000_0000));
        }
    }

    #[test]
    fn integers_strings_and_collections_are_ciborium_s_bytes() {
        for n in [
            0u64,
            23,
            24,
            255,
            256,
            65535,
            65536,
            u64::from(u32::MAX),
            1 << 32,
            u64::MAX,
        ] {
            same_as_ciborium(&n);
            same_as_ciborium(&(n as i64));
            same_as_ciborium(&-(n as i64));
        }
        same_as_ciborium(&i64::MIN);
        same_as_ciborium(&(-1i8, 300i16, -70000i32, 5u8, 60000u16, 7u32));
        same_as_ciborium(&(
            true,
            false,
            (),
            'x',
            'é',
            "a longer string, over 23 bytes long",
        ));
        same_as_ciborium(&(Some(3u32), None::<u32>, vec![1.5f64, 2.0], [7u32; 3]));
        let map: std::collections::BTreeMap<String, Vec<u8>> =
            [("k".to_string(), vec![1, 2]), ("j".into(), vec![])].into();
        same_as_ciborium(&map);
        same_as_ciborium(&serde_bytes::ByteBuf::from(vec![0u8; 300]));
        same_as_ciborium(&"x".repeat(70_000));
    }
}
