//! The per-tick rows of a daemon's CSV (`plant.csv`, `controller.csv`), stored during the loop in
//! memory reserved and pre-faulted before it.
//!
//! A row is a sequence number, a fixed number of floats that the role lays out, and optionally
//! one 0/1 flag column (the plant's `late`). [`Rows::push`] copies the row's parts in place and
//! allocates nothing; a row beyond the capacity is counted in [`Rows::dropped`], not stored.

use std::io::Write;

use fuzzloop_rt::memory::prefault;

/// The rows of one daemon's CSV.
#[derive(Debug, Clone)]
pub struct Rows {
    header: Vec<String>,
    flag: Option<String>,
    width: usize,
    seq: Vec<u64>,
    values: Vec<f64>,
    flags: Vec<bool>,
    dropped: u64,
}

impl Rows {
    /// Room for `capacity` rows. `header` names the columns after `seq` (its length is the row's
    /// width); `flag` names the last, 0/1 column, if there is one.
    pub fn new(header: Vec<String>, flag: Option<&str>, capacity: usize) -> Self {
        let width = header.len();
        let mut rows = Rows {
            header,
            flag: flag.map(str::to_string),
            width,
            seq: Vec::with_capacity(capacity),
            values: Vec::with_capacity(capacity * width),
            flags: Vec::with_capacity(if flag.is_some() { capacity } else { 0 }),
            dropped: 0,
        };
        // Mapped now, not by page faults in the loop (and RSS stays flat through the run).
        prefault(&mut rows.seq);
        prefault(&mut rows.values);
        prefault(&mut rows.flags);
        rows
    }

    /// The bytes one row takes (its share of the memory reserved before the loop).
    pub fn bytes_per_row(&self) -> usize {
        std::mem::size_of::<u64>()
            + if self.flag.is_some() {
                std::mem::size_of::<bool>()
            } else {
                0
            }
            + self.width * std::mem::size_of::<f64>()
    }

    /// Appends a row: `parts` laid end to end must make the header's width. Allocates nothing.
    /// Returns false (and counts the row as dropped) when the rows are full.
    #[inline]
    pub fn push(&mut self, seq: u64, parts: &[&[f64]], flag: bool) -> bool {
        if self.seq.len() == self.seq.capacity() {
            self.dropped += 1;
            return false;
        }
        debug_assert_eq!(parts.iter().map(|p| p.len()).sum::<usize>(), self.width);
        self.seq.push(seq);
        for p in parts {
            self.values.extend_from_slice(p);
        }
        if self.flag.is_some() {
            self.flags.push(flag);
        }
        true
    }

    /// The number of rows stored.
    pub fn len(&self) -> usize {
        self.seq.len()
    }

    /// No rows yet.
    pub fn is_empty(&self) -> bool {
        self.seq.is_empty()
    }

    /// Rows that did not fit.
    pub fn dropped(&self) -> u64 {
        self.dropped
    }

    /// Writes the CSV: `seq`, the header, the flag column; floats in Rust's shortest round-trip
    /// form.
    pub fn write_csv<W: Write + ?Sized>(&self, out: &mut W) -> std::io::Result<()> {
        write!(out, "seq")?;
        for h in self.header.iter().chain(&self.flag) {
            write!(out, ",{h}")?;
        }
        writeln!(out)?;
        for (r, seq) in self.seq.iter().enumerate() {
            write!(out, "{seq}")?;
            for v in &self.values[r * self.width..(r + 1) * self.width] {
                write!(out, ",{v}")?;
            }
            if self.flag.is_some() {
                write!(out, ",{}", u8::from(self.flags[r]))?;
            }
            writeln!(out)?;
        }
        Ok(())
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
        let mut rows = Rows::new(names(&["t", "y1", "v1"]), None, 1);
        assert!(rows.push(3, &[&[0.003], &[0.5], &[-1.5]], false));
        assert!(!rows.push(4, &[&[0.004], &[0.0], &[0.0]], false));
        assert_eq!((rows.len(), rows.dropped()), (1, 1));
        let mut out = Vec::new();
        rows.write_csv(&mut out).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "seq,t,y1,v1\n3,0.003,0.5,-1.5\n"
        );
    }

    #[test]
    fn a_flag_column_comes_last() {
        let mut rows = Rows::new(names(&["t", "x"]), Some("late"), 4);
        rows.push(0, &[&[0.0, 1.0]], false);
        rows.push(1, &[&[0.001, 2.0]], true);
        let mut out = Vec::new();
        rows.write_csv(&mut out).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "seq,t,x,late\n0,0,1,0\n1,0.001,2,1\n"
        );
        assert_eq!(rows.bytes_per_row(), 8 + 1 + 16);
    }
}
