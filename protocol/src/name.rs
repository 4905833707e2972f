//! Fixed-size, NUL-padded UTF-8 names, as the descriptor carries them (`plant_name`,
//! `signal_names`): the bytes of the name, then zero bytes up to the field's size. A name that
//! fills the whole field has no terminating NUL.

/// Why a name cannot be encoded into, or decoded from, a fixed-size field.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum NameError {
    /// The name is longer than the field.
    #[error("name is {len} bytes long, the field holds at most {max}")]
    TooLong {
        /// The name's length in bytes.
        len: usize,
        /// The field's size in bytes.
        max: usize,
    },
    /// The name contains a NUL byte, which would end it early.
    #[error("name contains a NUL byte")]
    ContainsNul,
    /// The field's bytes before the first NUL are not UTF-8.
    #[error("name is not valid UTF-8")]
    NotUtf8,
    /// A non-zero byte follows the first NUL: the padding is not clean.
    #[error("name has non-zero bytes after its NUL padding starts")]
    DirtyPadding,
}

/// Encodes `name` into a NUL-padded field of `N` bytes.
///
/// ```
/// let field: [u8; 8] = fuzzloop_protocol::encode_name("y1").unwrap();
/// assert_eq!(&field, b"y1\0\0\0\0\0\0");
/// ```
pub fn encode_name<const N: usize>(name: &str) -> Result<[u8; N], NameError> {
    let bytes = name.as_bytes();
    if bytes.len() > N {
        return Err(NameError::TooLong {
            len: bytes.len(),
            max: N,
        });
    }
    if bytes.contains(&0) {
        return Err(NameError::ContainsNul);
    }
    let mut field = [0u8; N];
    field[..bytes.len()].copy_from_slice(bytes);
    Ok(field)
}

/// Decodes a NUL-padded field back into the name it holds (borrowed from the field).
///
/// ```
/// assert_eq!(fuzzloop_protocol::decode_name(b"y1\0\0"), Ok("y1"));
/// ```
pub fn decode_name(field: &[u8]) -> Result<&str, NameError> {
    let len = field.iter().position(|&b| b == 0).unwrap_or(field.len());
    if field[len..].iter().any(|&b| b != 0) {
        return Err(NameError::DirtyPadding);
    }
    core::str::from_utf8(&field[..len]).map_err(|_| NameError::NotUtf8)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trips_and_fills_the_field() {
        let f: [u8; 4] = encode_name("abcd").unwrap();
        assert_eq!(decode_name(&f), Ok("abcd"));
        let f: [u8; 4] = encode_name("").unwrap();
        assert_eq!(decode_name(&f), Ok(""));
        let f: [u8; 16] = encode_name("θ_1").unwrap();
        assert_eq!(decode_name(&f), Ok("θ_1"));
    }

    #[test]
    fn refuses_bad_names() {
        assert_eq!(
            encode_name::<2>("abc"),
            Err(NameError::TooLong { len: 3, max: 2 })
        );
        assert_eq!(encode_name::<4>("a\0b"), Err(NameError::ContainsNul));
        assert_eq!(decode_name(&[0xff, 0, 0]), Err(NameError::NotUtf8));
        assert_eq!(decode_name(b"a\0b"), Err(NameError::DirtyPadding));
    }
}
