//! The trace of a closed-loop run, in memory and as `trace.csv` (contract.md).
//!
//! Row k is tick k at t = k·T. The columns are `t`; `yr1`, `y1`, `yr2`, `y2`, ...; the true states
//! `x11`, `x12`, ..., `x21`, ... (absent for an external plant); the estimates `xh11`, ...; `v1`, ...;
//! and `u1`, ... (absent for an external plant). Floats are written with `{}` (Rust's shortest
//! round-trip form), so that a trace read back compares to 1e-12 and better.

use std::io::{self, BufRead, BufWriter, Write};
use std::path::Path;

/// Where each quantity sits in a trace row.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TraceLayout {
    /// Subsystem orders m_i (the x and x̂ columns follow them).
    pub orders: Vec<usize>,
    /// Whether the true plant state x and the applied input u are recorded.
    pub true_state: bool,
}

impl TraceLayout {
    /// A layout for subsystems of the given orders.
    pub fn new(orders: &[usize], true_state: bool) -> Self {
        TraceLayout {
            orders: orders.to_vec(),
            true_state,
        }
    }

    /// The number of outputs (= inputs = subsystems).
    pub fn n(&self) -> usize {
        self.orders.len()
    }

    /// The number of states Σ m_i.
    pub fn n_states(&self) -> usize {
        self.orders.iter().sum()
    }

    /// The column of `t`.
    pub fn t(&self) -> usize {
        0
    }

    /// The column of y_{i,r} (i 0-based).
    pub fn yr(&self, i: usize) -> usize {
        1 + 2 * i
    }

    /// The column of y_i (i 0-based).
    pub fn y(&self, i: usize) -> usize {
        2 + 2 * i
    }

    /// The column of the true state with flat index `k`, when recorded.
    pub fn x(&self, k: usize) -> Option<usize> {
        self.true_state.then(|| 1 + 2 * self.n() + k)
    }

    /// The column of the estimate x̂ with flat index `k`.
    pub fn xh(&self, k: usize) -> usize {
        1 + 2 * self.n() + if self.true_state { self.n_states() } else { 0 } + k
    }

    /// The column of the command v_i.
    pub fn v(&self, i: usize) -> usize {
        self.xh(self.n_states()) + i
    }

    /// The column of the applied input u_i = DZ(v_i), when recorded.
    pub fn u(&self, i: usize) -> Option<usize> {
        self.true_state.then(|| self.v(self.n()) + i)
    }

    /// The number of columns.
    pub fn width(&self) -> usize {
        self.v(self.n()) + if self.true_state { self.n() } else { 0 }
    }

    /// State suffixes `11`, `12`, ..., `21`, ... in flat order.
    pub fn state_suffixes(&self) -> Vec<String> {
        let mut out = Vec::with_capacity(self.n_states());
        for (i, &m) in self.orders.iter().enumerate() {
            for j in 0..m {
                out.push(format!("{}{}", i + 1, j + 1));
            }
        }
        out
    }

    /// The header names, in column order.
    pub fn columns(&self) -> Vec<String> {
        let mut c = vec!["t".to_string()];
        for i in 1..=self.n() {
            c.push(format!("yr{i}"));
            c.push(format!("y{i}"));
        }
        let suffixes = self.state_suffixes();
        if self.true_state {
            c.extend(suffixes.iter().map(|s| format!("x{s}")));
        }
        c.extend(suffixes.iter().map(|s| format!("xh{s}")));
        c.extend((1..=self.n()).map(|i| format!("v{i}")));
        if self.true_state {
            c.extend((1..=self.n()).map(|i| format!("u{i}")));
        }
        c
    }
}

/// A recorded run: a header and rows of f64, stored row-major.
#[derive(Debug, Clone, PartialEq)]
pub struct Trace {
    columns: Vec<String>,
    data: Vec<f64>,
}

/// Why a `trace.csv` could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TraceReadError {
    /// The file could not be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        source: io::Error,
    },
    /// The file is not a trace.
    #[error("{path}:{line}: {message}")]
    Format {
        /// The file.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What is wrong.
        message: String,
    },
}

impl Trace {
    /// An empty trace with these columns, with room for `rows` rows.
    pub fn new(columns: Vec<String>, rows: usize) -> Self {
        let width = columns.len();
        Trace {
            columns,
            data: Vec::with_capacity(rows.saturating_mul(width)),
        }
    }

    /// An empty trace for `layout`, with room for `rows` rows.
    pub fn with_layout(layout: &TraceLayout, rows: usize) -> Self {
        Self::new(layout.columns(), rows)
    }

    /// The header.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// The number of columns.
    pub fn width(&self) -> usize {
        self.columns.len()
    }

    /// The number of rows.
    pub fn len(&self) -> usize {
        self.data.len().checked_div(self.width()).unwrap_or(0)
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Appends a row; it must have [`Trace::width`] entries (extra entries are dropped, missing
    /// ones written as NaN). Allocates nothing while the capacity given to [`Trace::new`] lasts.
    pub fn push(&mut self, row: &[f64]) {
        let w = self.width();
        if row.len() >= w {
            self.data.extend_from_slice(&row[..w]);
        } else {
            self.data.extend_from_slice(row);
            self.data
                .extend(std::iter::repeat_n(f64::NAN, w - row.len()));
        }
    }

    /// Row `k`.
    pub fn row(&self, k: usize) -> &[f64] {
        let w = self.width();
        &self.data[k * w..(k + 1) * w]
    }

    /// All rows.
    pub fn rows(&self) -> impl ExactSizeIterator<Item = &[f64]> {
        self.data.chunks_exact(self.width().max(1))
    }

    /// The index of the column called `name`.
    pub fn column_index(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// Column `c` as a vector.
    pub fn column(&self, c: usize) -> Vec<f64> {
        self.rows().map(|r| r[c]).collect()
    }

    /// Keeps every `step`-th row (row 0, step, 2·step, ...).
    pub fn decimate(&self, step: usize) -> Trace {
        let step = step.max(1);
        let mut out = Trace::new(self.columns.clone(), self.len() / step + 1);
        for r in self.rows().step_by(step) {
            out.push(r);
        }
        out
    }

    /// Writes the trace as CSV: a header row, then one line per row, floats in shortest round-trip
    /// form.
    pub fn write_csv<W: Write>(&self, w: W) -> io::Result<()> {
        let mut w = BufWriter::new(w);
        writeln!(w, "{}", self.columns.join(","))?;
        for row in self.rows() {
            for (k, v) in row.iter().enumerate() {
                if k > 0 {
                    w.write_all(b",")?;
                }
                write!(w, "{}", fuzzloop_rt::space::CsvFloat(*v))?;
            }
            w.write_all(b"\n")?;
        }
        w.flush()
    }

    /// Writes `trace.csv` to `path` (through its reserved room, never cut:
    /// [`fuzzloop_rt::out_dir::write_file`]).
    pub fn write_csv_file(&self, path: &Path) -> io::Result<()> {
        fuzzloop_rt::out_dir::write_file(path, |w| self.write_csv(w))
    }

    /// Reads a trace written by [`Trace::write_csv`].
    pub fn read_csv_file(path: &Path) -> Result<Trace, TraceReadError> {
        let p = path.display().to_string();
        let file = std::fs::File::open(path).map_err(|source| TraceReadError::Io {
            path: p.clone(),
            source,
        })?;
        Self::read_csv(io::BufReader::new(file), &p)
    }

    /// Reads a trace from CSV text; `name` labels errors.
    pub fn read_csv<R: BufRead>(r: R, name: &str) -> Result<Trace, TraceReadError> {
        let mut lines = r.lines();
        let format = |line: usize, message: String| TraceReadError::Format {
            path: name.to_string(),
            line,
            message,
        };
        let io = |source| TraceReadError::Io {
            path: name.to_string(),
            source,
        };
        let header = lines
            .next()
            .ok_or_else(|| format(1, "empty file, expected a header".into()))?
            .map_err(io)?;
        let columns: Vec<String> = header.split(',').map(|s| s.trim().to_string()).collect();
        let mut trace = Trace::new(columns, 0);
        let mut row = Vec::with_capacity(trace.width());
        for (k, line) in lines.enumerate() {
            let line = line.map_err(io)?;
            if line.trim().is_empty() {
                continue;
            }
            row.clear();
            for field in line.split(',') {
                let v = field
                    .trim()
                    .parse::<f64>()
                    .map_err(|_| format(k + 2, format!("`{field}` is not a number")))?;
                row.push(v);
            }
            if row.len() != trace.width() {
                return Err(format(
                    k + 2,
                    format!("{} fields, the header has {}", row.len(), trace.width()),
                ));
            }
            trace.push(&row);
        }
        Ok(trace)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_matches_the_contract() {
        let l = TraceLayout::new(&[2, 2], true);
        assert_eq!(
            l.columns(),
            [
                "t", "yr1", "y1", "yr2", "y2", "x11", "x12", "x21", "x22", "xh11", "xh12", "xh21",
                "xh22", "v1", "v2", "u1", "u2"
            ]
        );
        assert_eq!(l.width(), 17);
        assert_eq!(
            (l.x(0), l.xh(0), l.v(0), l.u(1)),
            (Some(5), 9, 13, Some(16))
        );
        let ext = TraceLayout::new(&[3], false);
        assert_eq!(
            ext.columns(),
            ["t", "yr1", "y1", "xh11", "xh12", "xh13", "v1"]
        );
        assert_eq!((ext.x(0), ext.u(0), ext.width()), (None, None, 7));
    }

    #[test]
    fn csv_round_trips_exactly() {
        let l = TraceLayout::new(&[2], true);
        let mut t = Trace::with_layout(&l, 3);
        let vals = [
            0.1,
            1.0 / 3.0,
            -2.5e-8,
            1e12,
            f64::MIN_POSITIVE,
            -0.0,
            7.0,
            123.456,
            1e-300,
        ];
        t.push(&vals[..l.width()]);
        t.push(&[std::f64::consts::PI; 8]); // one short: padded with NaN
        let mut buf = Vec::new();
        t.write_csv(&mut buf).unwrap();
        let text = String::from_utf8(buf.clone()).unwrap();
        assert!(
            text.starts_with("t,yr1,y1,x11,x12,xh11,xh12,v1,u1\n0.1,"),
            "{text}"
        );
        let back = Trace::read_csv(&buf[..], "mem").unwrap();
        assert_eq!(back.columns(), t.columns());
        assert_eq!(back.len(), 2);
        for (a, b) in back.rows().zip(t.rows()) {
            for (x, y) in a.iter().zip(b) {
                assert_eq!(x.to_bits(), y.to_bits());
            }
        }
    }

    #[test]
    fn read_reports_the_line() {
        let err = Trace::read_csv(&b"t,y1\n0,1\n0.1,x\n"[..], "f.csv").unwrap_err();
        assert_eq!(err.to_string(), "f.csv:3: `x` is not a number");
        let err = Trace::read_csv(&b"t,y1\n0\n"[..], "f.csv").unwrap_err();
        assert!(err.to_string().contains("f.csv:2"), "{err}");
    }

    #[test]
    fn decimate_keeps_every_nth() {
        let mut t = Trace::new(vec!["t".into()], 10);
        for k in 0..10 {
            t.push(&[k as f64]);
        }
        assert_eq!(t.decimate(4).column(0), [0.0, 4.0, 8.0]);
    }
}
