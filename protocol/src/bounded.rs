//! Lists with an upper bound on the wire: decoded without ever reserving room for more than
//! the bound, and refused at the length prefix when it claims more, so a crafted length
//! cannot make the decoder allocate.

use std::fmt;
use std::marker::PhantomData;

use serde::Deserialize;
use serde::de::{Deserializer, Error as _, SeqAccess, Visitor};

/// An element of a bounded list: the bound and what the elements are called in the error.
pub(crate) trait Bounded {
    /// The most elements one list may hold.
    const MAX: usize;
    /// The elements' name, plural ("detections"): the error says "at most 64 detections".
    const PLURAL: &'static str;
}

/// `#[serde(deserialize_with = "crate::bounded::at_most")]` on a `Vec<T: Bounded>`.
pub(crate) fn at_most<'de, D, T>(d: D) -> Result<Vec<T>, D::Error>
where
    D: Deserializer<'de>,
    T: Bounded + Deserialize<'de>,
{
    struct AtMost<T>(PhantomData<T>);
    impl<'de, T: Bounded + Deserialize<'de>> Visitor<'de> for AtMost<T> {
        type Value = Vec<T>;
        fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
            write!(f, "at most {} {}", T::MAX, T::PLURAL)
        }
        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Self::Value, A::Error> {
            let hint = seq.size_hint().unwrap_or(0);
            if hint > T::MAX {
                return Err(A::Error::invalid_length(hint, &self));
            }
            let mut out = Vec::with_capacity(hint);
            while let Some(item) = seq.next_element()? {
                if out.len() == T::MAX {
                    return Err(A::Error::invalid_length(T::MAX + 1, &self));
                }
                out.push(item);
            }
            Ok(out)
        }
    }
    d.deserialize_seq(AtMost(PhantomData))
}
