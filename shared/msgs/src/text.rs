//! Fixed-size UTF-8 text for reasons and names inside messages.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

/// Up to 192 bytes of UTF-8, zero-padded. Longer text is cut at a character boundary.
#[derive(Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::Text")]
pub struct Text {
    len: u32,
    bytes: [u8; Text::CAPACITY],
}

impl Text {
    /// Capacity in bytes.
    pub const CAPACITY: usize = 192;

    /// Empty text.
    pub const fn empty() -> Self {
        Text {
            len: 0,
            bytes: [0; Text::CAPACITY],
        }
    }

    /// Copies `s`, cut to the capacity at a character boundary.
    pub fn new(s: &str) -> Self {
        let mut end = s.len().min(Self::CAPACITY);
        while !s.is_char_boundary(end) {
            end -= 1;
        }
        let mut t = Self::empty();
        t.bytes[..end].copy_from_slice(&s.as_bytes()[..end]);
        t.len = end as u32;
        t
    }

    /// The text; invalid content (from a corrupt message) reads as an empty string.
    pub fn as_str(&self) -> &str {
        let n = (self.len as usize).min(Self::CAPACITY);
        let n = self.bytes[..n].iter().position(|&b| b == 0).unwrap_or(n);
        std::str::from_utf8(&self.bytes[..n]).unwrap_or("")
    }
}

impl Default for Text {
    fn default() -> Self {
        Self::empty()
    }
}

impl std::fmt::Debug for Text {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}", self.as_str())
    }
}

impl std::fmt::Display for Text {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_and_cut() {
        assert_eq!(Text::new("joint 3 dq").as_str(), "joint 3 dq");
        let long = "é".repeat(200);
        let t = Text::new(&long);
        assert!(t.as_str().len() <= Text::CAPACITY);
        assert!(t.as_str().chars().all(|c| c == 'é'));
        let mut bad = Text::new("ok");
        bad.len = 10_000;
        assert_eq!(bad.as_str(), "ok");
    }
}
