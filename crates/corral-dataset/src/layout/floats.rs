//! Floats in JSON: `J64`, which keeps NaN and the infinities readable (docs/dataset-format.md
//! §3.2).

#[allow(clippy::wildcard_imports)]
use super::*;

/// An `f64` in JSON: a number when finite, `"inf"` / `"-inf"` otherwise (JSON has no infinity).
/// NaN is never stored: the writer refuses episodes with NaN, and the reader refuses `"nan"`
/// (or any other spelling of NaN) as a corrupt value (`docs/dataset-format.md` §3.1).
#[derive(Debug, Clone, Copy)]
pub(crate) struct J64(pub(crate) f64);

impl Serialize for J64 {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let v = self.0;
        if v.is_finite() {
            s.serialize_f64(v)
        } else {
            s.serialize_str(&format_f64(v))
        }
    }
}

impl<'de> Deserialize<'de> for J64 {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = J64;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a number, \"inf\" or \"-inf\"")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<J64, E> {
                Ok(J64(v))
            }
            // Integers only appear in files not written by this crate (it writes `1.0`, not
            // `1`); the conversion is exact up to 2^53, like any JSON reader's.
            #[allow(clippy::cast_precision_loss)]
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<J64, E> {
                Ok(J64(v as f64))
            }
            #[allow(clippy::cast_precision_loss)]
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<J64, E> {
                Ok(J64(v as f64))
            }
            fn visit_str<E: de::Error>(self, v: &str) -> Result<J64, E> {
                parse_f64(v)
                    .map(J64)
                    .ok_or_else(|| E::custom(format!("bad float {v:?}")))
            }
        }
        d.deserialize_any(V)
    }
}

/// Text form of an `f64` in metadata tags and for non-finite JSON values: Rust's shortest
/// round-trip representation (`30.0`, `0.1`, `1e-7`), `inf`, `-inf`.
pub(crate) fn format_f64(v: f64) -> String {
    if v.is_nan() {
        "nan".to_owned()
    } else {
        format!("{v:?}")
    }
}

/// Inverse of [`format_f64`] for the values the format stores: also accepts whatever Rust's
/// `f64` parser accepts (`1e3`, `infinity`), except NaN, which is never stored.
pub(crate) fn parse_f64(s: &str) -> Option<f64> {
    s.parse::<f64>().ok().filter(|v| !v.is_nan())
}

pub(super) fn j64s(v: &[f64]) -> Vec<J64> {
    v.iter().copied().map(J64).collect()
}

pub(super) fn f64s(v: Vec<J64>) -> Vec<f64> {
    v.into_iter().map(|x| x.0).collect()
}

pub(super) fn j64_array<const N: usize>(v: &[f64; N]) -> [J64; N] {
    v.map(J64)
}

pub(super) fn f64_array<const N: usize>(v: [J64; N]) -> [f64; N] {
    v.map(|x| x.0)
}
