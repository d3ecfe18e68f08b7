//! Per-tick series buffered as columns: one time column per topic and one value column per
//! entity, preallocated, handed to Rerun (`send_columns`) when full or at a flush. Pushing a
//! row never allocates.

use rerun::{RecordingStream, Scalars, TimeColumn};

use crate::TIMELINE;

/// The buffered columns of one topic.
#[derive(Debug)]
pub struct Columns {
    nanos: Vec<i64>,
    paths: Vec<String>,
    values: Vec<Vec<f64>>,
    capacity: usize,
    sent_rows: u64,
}

impl Columns {
    /// One value column per entity path, `capacity` rows before a send.
    pub fn new(paths: Vec<String>, capacity: usize) -> Self {
        let capacity = capacity.max(1);
        let values = paths.iter().map(|_| Vec::with_capacity(capacity)).collect();
        Columns {
            nanos: Vec::with_capacity(capacity),
            paths,
            values,
            capacity,
            sent_rows: 0,
        }
    }

    /// The entity paths, in row order.
    pub fn paths(&self) -> &[String] {
        &self.paths
    }

    /// Appends one row at `tick`; `row` has one value per path (missing ones are NaN, extra
    /// ones ignored). Returns true when the buffer is full and must be sent.
    pub fn push(&mut self, tick: u64, row: &[f64]) -> bool {
        if self.nanos.len() >= self.capacity {
            // The caller did not send when told: keep the newest by dropping this row's slot
            // rather than growing (never happens with `Recorder`).
            return true;
        }
        self.nanos.push(tick_nanos(tick));
        for (i, col) in self.values.iter_mut().enumerate() {
            col.push(row.get(i).copied().unwrap_or(f64::NAN));
        }
        self.nanos.len() >= self.capacity
    }

    /// Rows waiting.
    pub fn len(&self) -> usize {
        self.nanos.len()
    }

    /// No rows waiting.
    pub fn is_empty(&self) -> bool {
        self.nanos.is_empty()
    }

    /// Rows sent so far.
    pub fn sent_rows(&self) -> u64 {
        self.sent_rows
    }

    /// Sends every waiting row, one chunk per entity, and empties the buffer (keeping its
    /// capacity).
    pub fn send(&mut self, rec: &RecordingStream) -> anyhow::Result<()> {
        if self.nanos.is_empty() {
            return Ok(());
        }
        let time = TimeColumn::new_duration_nanos(TIMELINE, self.nanos.iter().copied());
        let mut result = Ok(());
        for (path, col) in self.paths.iter().zip(self.values.iter_mut()) {
            let columns = Scalars::new(col.iter().copied()).columns_of_unit_batches();
            match columns {
                Ok(columns) => {
                    if let Err(e) = rec.send_columns(path.as_str(), [time.clone()], columns) {
                        result = Err(anyhow::anyhow!("send {path}: {e}"));
                    }
                }
                Err(e) => result = Err(anyhow::anyhow!("serialise {path}: {e}")),
            }
            col.clear();
        }
        self.sent_rows += self.nanos.len() as u64;
        self.nanos.clear();
        result
    }
}

/// Stack time of a tick in nanoseconds (1 tick = 1 ms).
pub fn tick_nanos(tick: u64) -> i64 {
    (tick.min(i64::MAX as u64 / 1_000_000) * 1_000_000) as i64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn push_fills_then_asks_for_a_send() {
        let mut c = Columns::new(vec!["a".into(), "b".into()], 3);
        assert!(!c.push(1, &[1.0, 2.0]));
        assert!(!c.push(2, &[1.0]));
        assert!(c.push(3, &[1.0, 2.0, 3.0]));
        assert_eq!(c.len(), 3);
        assert_eq!(c.values[0], vec![1.0, 1.0, 1.0]);
        assert_eq!(c.values[1][0], 2.0);
        assert!(c.values[1][1].is_nan());
        // Full: a further row is refused rather than growing the buffer.
        assert!(c.push(4, &[0.0, 0.0]));
        assert_eq!(c.len(), 3);
        assert_eq!(c.nanos, vec![1_000_000, 2_000_000, 3_000_000]);
    }

    #[test]
    fn tick_time_is_exact() {
        assert_eq!(tick_nanos(0), 0);
        assert_eq!(tick_nanos(5000), 5_000_000_000);
        assert!(tick_nanos(u64::MAX) > 0);
    }
}
