//! `mark`: an operator's mark during a lead-through (`unstuck mark`): "keep this pose". Nothing
//! in the stack acts on it; a teacher (`unstuck teach`, ARCHITECTURE §11.2) records the arm's
//! latest configuration as a waypoint when one arrives.

use iceoryx2_bb_derive_macros::ZeroCopySend;
use iceoryx2_bb_elementary_traits::zero_copy_send::ZeroCopySend;

use crate::{MsgError, Text};

/// One mark.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("unstuck::MarkMsg")]
pub struct MarkMsg {
    /// Client-chosen id (non-zero).
    pub id: u64,
    /// The waypoint's label (may be empty): a comment in the taught scenario.
    pub label: Text,
}

impl MarkMsg {
    /// Checks the id and the label (printable text: it becomes a TOML comment).
    pub fn validate(&self) -> Result<(), MsgError> {
        if self.id == 0 {
            return Err(MsgError::Invalid {
                msg: "mark",
                field: "id",
                detail: "must be non-zero".into(),
            });
        }
        if self.label.as_str().chars().any(char::is_control) {
            return Err(MsgError::Invalid {
                msg: "mark",
                field: "label",
                detail: "must not contain control characters (a line break, a tab)".into(),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mark_needs_an_id_and_a_one_line_label() {
        let ok = MarkMsg {
            id: 3,
            label: Text::new("above the bin"),
        };
        assert!(ok.validate().is_ok());
        let e = MarkMsg { id: 0, ..ok }.validate().unwrap_err().to_string();
        assert!(e.contains("id") && e.contains("non-zero"), "{e}");
        let e = MarkMsg {
            label: Text::new("two\nlines"),
            ..ok
        }
        .validate()
        .unwrap_err()
        .to_string();
        assert!(e.contains("label"), "{e}");
    }
}
