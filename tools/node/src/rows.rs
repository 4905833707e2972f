//! The per-tick rows of a daemon's CSV (`plant.csv`, `controller.csv`), stored during the loop in
//! the daemon's flight record ([`crate::flight`]): memory reserved and touched before the loop,
//! in a file that outlives the process when the record is live.
//!
//! A row is a sequence number, a fixed number of floats that the role lays out, and optionally
//! 0/1 flag columns last (the plant's `late` and `skipped`), held as the bits of one word. [`Rows::push`] copies the row's parts in place and
//! allocates nothing; a row beyond the capacity is counted in [`Rows::dropped`], not stored.

use std::io::Write;

use crate::files::Mode;
use crate::flight::{FLIGHT_SCHEMA_VERSION, FlightMeta, FlightRecord};

/// The rows of one daemon's CSV, in its flight record.
#[derive(Debug)]
pub struct Rows {
    record: FlightRecord,
    flag: bool,
    width: usize,
}

impl Rows {
    /// Room for `capacity` rows in memory only. `header` names the columns after `seq` (its
    /// length is the row's width); `flags` names the last, 0/1 columns, if there are any.
    pub fn new(header: Vec<String>, flags: &[&str], capacity: usize) -> Self {
        Self::in_record(FlightRecord::in_memory(FlightMeta {
            schema_version: FLIGHT_SCHEMA_VERSION,
            role: String::new(),
            daemon: String::new(),
            pid: std::process::id(),
            header,
            flags: flags.iter().map(|f| f.to_string()).collect(),
            phases: Vec::new(),
            reasons: Vec::new(),
            capacity: capacity as u64,
            period_s: 0.0,
            config: String::new(),
            loop_name: String::new(),
            mode: Mode::Run,
            transport: String::new(),
        }))
    }

    /// The rows of `record` (its header and flag are the CSV's).
    pub fn in_record(record: FlightRecord) -> Self {
        Rows {
            flag: !record.meta().flags.is_empty(),
            width: record.meta().header.len(),
            record,
        }
    }

    /// The flight record the rows are in.
    pub fn record(&self) -> &FlightRecord {
        &self.record
    }

    /// The flight record, to store samples and counters beside the rows.
    pub fn record_mut(&mut self) -> &mut FlightRecord {
        &mut self.record
    }

    /// The bytes one row takes (its share of the memory reserved before the loop).
    pub fn bytes_per_row(&self) -> usize {
        std::mem::size_of::<u64>() * (1 + self.width + usize::from(self.flag))
    }

    /// Appends a row: `parts` laid end to end must make the header's width; `flags` holds the
    /// flag columns' bits (bit i: the i-th). Allocates nothing. Returns false (and counts the
    /// row as dropped) when the rows are full.
    #[inline]
    pub fn push(&mut self, seq: u64, parts: &[&[f64]], flags: u64) -> bool {
        debug_assert_eq!(parts.iter().map(|p| p.len()).sum::<usize>(), self.width);
        self.record.push_row(seq, parts, self.flag.then_some(flags))
    }

    /// The number of rows stored.
    pub fn len(&self) -> usize {
        self.record.rows() as usize
    }

    /// No rows yet.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Rows that did not fit.
    pub fn dropped(&self) -> u64 {
        self.record.dropped()
    }

    /// Writes the CSV: `seq`, the header, the flag column; floats in Rust's shortest round-trip
    /// form ([`fuzzloop_rt::space::CsvFloat`]).
    pub fn write_csv<W: Write + ?Sized>(&self, out: &mut W) -> std::io::Result<()> {
        self.record.write_csv(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(n: &[&str]) -> Vec<String> {
        n.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn rows_write_as_csv_and_count_what_does_not_fit() {
        let mut rows = Rows::new(names(&["t", "y1", "v1"]), &[], 1);
        assert!(rows.push(3, &[&[0.003], &[0.5], &[-1.5]], 0));
        assert!(!rows.push(4, &[&[0.004], &[0.0], &[0.0]], 0));
        assert_eq!((rows.len(), rows.dropped()), (1, 1));
        let mut out = Vec::new();
        rows.write_csv(&mut out).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "seq,t,y1,v1\n3,0.003,0.5,-1.5\n"
        );
    }

    #[test]
    fn the_flag_columns_come_last() {
        let mut rows = Rows::new(names(&["t", "x"]), &["late", "skipped"], 4);
        rows.push(0, &[&[0.0, 1.0]], 0);
        rows.push(1, &[&[0.001, 2.0]], 1);
        rows.push(2, &[&[0.002, 3.0]], 2);
        let mut out = Vec::new();
        rows.write_csv(&mut out).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "seq,t,x,late,skipped\n0,0,1,0,0\n1,0.001,2,1,0\n2,0.002,3,0,1\n"
        );
        assert_eq!(rows.bytes_per_row(), 8 + 8 + 16);
    }
}
