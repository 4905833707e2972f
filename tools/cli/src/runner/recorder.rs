//! The telemetry recorder of `fuzzloop run --plant external`.
//!
//! An external plant may publish its true state on `fuzzloop/<loop>/telemetry` (descriptor flag
//! `1`, PROTOCOL.md). The controller never subscribes to it: the law is output feedback. So `run`
//! records it itself, in a thread of the parent process with an iceoryx2 node of its own
//! (`fuzzloop-recorder`): [`Recorder::start`] creates the subscriber before the plant can start
//! ticking (it is opened before the controller even runs), the thread drains it every
//! millisecond, and [`Recorder::stop`] returns the [`Recording`].
//!
//! Samples are checked (`Telemetry::check`) and must come from one plant run (the first run id
//! seen) with one shape (the first sample's `n_states`, `n_inputs`); the others are counted and
//! dropped.
//!
//! **Bounded, whatever the plant sends** (issue 14). The recording keeps at most one sample per
//! tick of the run: a sample whose `seq` is not below the run's N ticks, or whose `seq` was
//! already recorded (the first one is kept), is counted and dropped. So the recording holds at
//! most N samples of 424 bytes, plus a bit set of N bits (which ticks it has), plus nothing: a
//! plant that floods its telemetry (many samples a tick, repeats, `seq` ≥ N) cannot grow
//! `run`'s memory past that, and `trace.csv` keeps one row per tick. The drops are reported as
//! one `dropped_samples` fault ([`Recording::fault`], docs/faults.md). Each drain of the
//! subscriber takes at most its queue's depth ([`DRAIN_MAX`]), so that a plant publishing
//! faster than the recorder reads cannot keep the thread from its stop flag. [`Recording::plant_trace`] turns the recording into the rows of a `plant.csv`
//! (`seq,t,y..,x..,v..,u..,late`), with y as the controller received it, so that the merge builds
//! the same trace as for the simulated plant, true state included.
//!
//! Nothing here is on a hot path: it runs in `run`'s process, next to the supervision.

use std::collections::HashMap;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::Duration;

use fuzzloop_faults::{Fault, FaultKind};
use fuzzloop_protocol::plant_to_recorder::TELEMETRY_FLAG_HELD;
use fuzzloop_protocol::{ServiceNames, Telemetry, services};
use fuzzloop_transport::iox::{Iceoryx2Options, pubsub};

use crate::runner::trace::Trace;

/// Why the recorder could not start.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("telemetry recorder: cannot set up {what}: {reason}")]
pub struct RecorderError {
    /// What was being set up.
    pub what: String,
    /// iceoryx2's reason.
    pub reason: String,
}

fn err(what: impl Into<String>, reason: impl std::fmt::Debug) -> RecorderError {
    RecorderError {
        what: what.into(),
        reason: format!("{reason:?}"),
    }
}

/// What the recorder received.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Recording {
    /// The plant run the samples came from (the first run id seen), if any came.
    pub run_id: Option<u64>,
    /// The number of true states per sample.
    pub n_states: usize,
    /// The number of inputs per sample.
    pub n_inputs: usize,
    /// The accepted samples, in arrival order: at most one per tick `seq < ticks`, so at most
    /// `ticks` samples (the vector never holds more room than that either).
    pub samples: Vec<Telemetry>,
    /// Samples that failed `Telemetry::check`, or had another shape than the first.
    pub rejected: u64,
    /// Samples of another plant run.
    pub foreign: u64,
    /// Samples of a tick outside the run: `seq` ≥ `ticks`.
    pub out_of_run: u64,
    /// Samples of a tick already recorded (the first one is kept).
    pub duplicate: u64,
    /// The run's ticks N: samples `0..N` are kept.
    ticks: u64,
    /// Which ticks have a sample: bit `k % 64` of word `k / 64`.
    seen: Vec<u64>,
    /// When the first sample was dropped: the highest tick recorded by then, and its time.
    first_drop: Option<(u64, f64)>,
}

/// The most samples one drain takes from the subscriber: its queue's depth (PROTOCOL.md §2).
pub const DRAIN_MAX: usize = services::TELEMETRY.subscriber_max_buffer_size;

impl Recording {
    /// An empty recording of a run of `ticks` ticks (samples `seq < ticks` are kept).
    pub fn new(ticks: u64) -> Self {
        Recording {
            ticks,
            seen: vec![0; ticks.div_ceil(64) as usize],
            ..Default::default()
        }
    }

    /// The run's ticks N.
    pub fn ticks(&self) -> u64 {
        self.ticks
    }

    /// Samples dropped for any reason.
    pub fn dropped(&self) -> u64 {
        self.rejected + self.foreign + self.out_of_run + self.duplicate
    }

    fn drop_one(&mut self, counter: fn(&mut Self) -> &mut u64) {
        *counter(self) += 1;
        if self.first_drop.is_none() {
            let last = self.samples.iter().max_by_key(|s| s.seq);
            self.first_drop = Some(last.map_or((0, 0.0), |s| (s.seq, s.t_plant_s)));
        }
    }

    fn take(&mut self, s: &Telemetry) {
        if s.check().is_err() {
            return self.drop_one(|r| &mut r.rejected);
        }
        match self.run_id {
            None => {
                self.run_id = Some(s.run_id);
                self.n_states = s.n_states as usize;
                self.n_inputs = s.n_inputs as usize;
            }
            Some(r) if r != s.run_id => return self.drop_one(|r| &mut r.foreign),
            Some(_) => {}
        }
        if s.n_states as usize != self.n_states || s.n_inputs as usize != self.n_inputs {
            return self.drop_one(|r| &mut r.rejected);
        }
        if s.seq >= self.ticks {
            return self.drop_one(|r| &mut r.out_of_run);
        }
        let (word, bit) = ((s.seq / 64) as usize, 1u64 << (s.seq % 64));
        if self.seen[word] & bit != 0 {
            return self.drop_one(|r| &mut r.duplicate);
        }
        self.seen[word] |= bit;
        if self.samples.len() == self.samples.capacity() {
            // Grow by doubling, but never past room for N samples.
            let room = self.ticks as usize - self.samples.len();
            self.samples
                .reserve_exact(self.samples.len().max(64).min(room));
        }
        self.samples.push(*s);
    }

    /// The `dropped_samples` fault of report.json: every sample dropped, by reason, with the
    /// highest tick recorded when the first was dropped. `None` when none was.
    pub fn fault(&self) -> Option<Fault> {
        let (tick, t_s) = self.first_drop?;
        let reasons = [
            ("out_of_run", self.out_of_run),
            ("duplicate", self.duplicate),
            ("foreign_run", self.foreign),
            ("invalid", self.rejected),
        ];
        let by: Vec<String> = reasons
            .iter()
            .filter(|(_, n)| *n > 0)
            .map(|(k, n)| format!("{k} {n}"))
            .collect();
        Some(fuzzloop_faults::fault_entry(
            FaultKind::DroppedSamples,
            self.dropped(),
            tick,
            t_s,
            None,
            &format!(
                "telemetry: {} (the recorder keeps one sample per tick k < {})",
                by.join(", "),
                self.ticks
            ),
        ))
    }

    /// Ticks whose command was late (the plant held the previous one): telemetry flag `1`.
    pub fn held(&self) -> u64 {
        self.samples
            .iter()
            .filter(|s| s.flags & TELEMETRY_FLAG_HELD != 0)
            .count() as u64
    }

    /// Whether the recording fits a controller of these subsystem orders: n_inputs = n and
    /// n_states = Σ m_i (so that x_{i,j} lines up with x̂_{i,j}).
    pub fn fits(&self, orders: &[usize]) -> bool {
        !self.samples.is_empty()
            && self.n_inputs == orders.len()
            && self.n_states == orders.iter().sum::<usize>()
    }

    /// The rows of a `plant.csv` (`seq,t,y1..,x11..,v1..,u1..,late`), one per sample in `seq`
    /// order (a repeated `seq` keeps its first sample). y is the one the controller received
    /// for that `seq` (`controller.csv`'s `y..`); for a tick the controller has no row of, y_i is
    /// x_{i,1}, as in the plant class of eq. (1). `None` when the recording does not
    /// [fit](Self::fits) `orders`.
    pub fn plant_trace(&self, orders: &[usize], controller: Option<&Trace>) -> Option<Trace> {
        if !self.fits(orders) {
            return None;
        }
        let n = orders.len();
        let mut names = vec!["seq".to_string(), "t".to_string()];
        names.extend((1..=n).map(|i| format!("y{i}")));
        for (i, &m) in orders.iter().enumerate() {
            names.extend((1..=m).map(|j| format!("x{}{j}", i + 1)));
        }
        names.extend((1..=n).map(|i| format!("v{i}")));
        names.extend((1..=n).map(|i| format!("u{i}")));
        names.push("late".into());

        // y by seq from the controller's rows.
        let ctl_y: HashMap<u64, Vec<f64>> = controller
            .and_then(|c| {
                let seq = c.column_index("seq")?;
                let ys = (1..=n)
                    .map(|i| c.column_index(&format!("y{i}")))
                    .collect::<Option<Vec<_>>>()?;
                Some(
                    c.rows()
                        .map(|r| (r[seq] as u64, ys.iter().map(|&k| r[k]).collect()))
                        .collect(),
                )
            })
            .unwrap_or_default();
        // x_{i,1}'s index in x.
        let first: Vec<usize> = orders
            .iter()
            .scan(0, |off, &m| {
                let at = *off;
                *off += m;
                Some(at)
            })
            .collect();

        let mut order: Vec<&Telemetry> = self.samples.iter().collect();
        order.sort_by_key(|s| s.seq);
        order.dedup_by_key(|s| s.seq);
        let mut trace = Trace::new(names, order.len());
        let mut row = Vec::with_capacity(trace.width());
        for s in order {
            row.clear();
            row.push(s.seq as f64);
            row.push(s.t_plant_s);
            match ctl_y.get(&s.seq) {
                Some(y) => row.extend_from_slice(y),
                None => row.extend(first.iter().map(|&k| s.x[k])),
            }
            row.extend_from_slice(&s.x[..self.n_states]);
            row.extend_from_slice(&s.v[..n]);
            row.extend_from_slice(&s.u[..n]);
            row.push(if s.flags & TELEMETRY_FLAG_HELD != 0 {
                1.0
            } else {
                0.0
            });
            trace.push(&row);
        }
        Some(trace)
    }

    /// The samples as `telemetry.csv` rows: `seq,t,x1..,v1..,u1..,flags` (the states numbered
    /// as the plant sent them).
    pub fn telemetry_trace(&self) -> Trace {
        let mut names = vec!["seq".to_string(), "t".to_string()];
        names.extend((1..=self.n_states).map(|k| format!("x{k}")));
        names.extend((1..=self.n_inputs).map(|i| format!("v{i}")));
        names.extend((1..=self.n_inputs).map(|i| format!("u{i}")));
        names.push("flags".into());
        let mut trace = Trace::new(names, self.samples.len());
        let mut row = Vec::with_capacity(trace.width());
        for s in &self.samples {
            row.clear();
            row.push(s.seq as f64);
            row.push(s.t_plant_s);
            row.extend_from_slice(&s.x[..self.n_states]);
            row.extend_from_slice(&s.v[..self.n_inputs]);
            row.extend_from_slice(&s.u[..self.n_inputs]);
            row.push(f64::from(s.flags));
            trace.push(&row);
        }
        trace
    }
}

/// A running recorder thread.
#[derive(Debug)]
pub struct Recorder {
    stop: Arc<AtomicBool>,
    handle: JoinHandle<Recording>,
}

/// How often the thread drains the subscriber. Its queue holds 1024 samples (PROTOCOL.md), a
/// second at 1 kHz, so 1 ms is ample.
const POLL: Duration = Duration::from_millis(1);

impl Recorder {
    /// Opens `fuzzloop/<loop>/telemetry` (with the protocol's settings, in the iceoryx2 domain
    /// of `opts`) and subscribes to it, then records the samples of ticks `0..ticks` in a thread
    /// until [`stop`](Self::stop).
    /// Returns once the subscriber exists, so no sample published after this returns is lost.
    pub fn start(opts: &Iceoryx2Options, ticks: u64) -> Result<Self, RecorderError> {
        let names = ServiceNames::new(&opts.loop_name).map_err(|e| err("the loop name", e))?;
        let opts = opts.clone();
        let stop = Arc::new(AtomicBool::new(false));
        let (ready_tx, ready_rx) = std::sync::mpsc::channel::<Result<(), RecorderError>>();
        let stop_flag = stop.clone();
        let handle = std::thread::Builder::new()
            .name("telemetry-recorder".into())
            .spawn(move || {
                let mut rec = Recording::new(ticks);
                // Node, service and subscriber live in this thread only.
                let setup = || -> Result<_, RecorderError> {
                    // The one node and service path of the daemons: the domain checked as this
                    // OS user's own, the settings for equality (issue 14).
                    let node =
                        opts.create_node("fuzzloop-recorder")
                            .map_err(|e| RecorderError {
                                what: "the recorder's iceoryx2 node".into(),
                                reason: e.to_string(),
                            })?;
                    let svc = pubsub::<Telemetry>(&node, names.telemetry(), &services::TELEMETRY)
                        .map_err(|e| RecorderError {
                        what: format!("service {}", names.telemetry().as_str()),
                        reason: e.to_string(),
                    })?;
                    let sub = svc
                        .subscriber_builder()
                        .create()
                        .map_err(|e| err("the telemetry subscriber", e))?;
                    Ok((sub, svc, node))
                };
                let (sub, _svc, _node) = match setup() {
                    Ok(s) => {
                        let _ = ready_tx.send(Ok(()));
                        s
                    }
                    Err(e) => {
                        let _ = ready_tx.send(Err(e));
                        return rec;
                    }
                };
                let drain = |rec: &mut Recording| {
                    for _ in 0..DRAIN_MAX {
                        match sub.receive() {
                            Ok(Some(s)) => rec.take(s.payload()),
                            _ => break,
                        }
                    }
                };
                while !stop_flag.load(Ordering::Relaxed) {
                    drain(&mut rec);
                    std::thread::sleep(POLL);
                }
                drain(&mut rec);
                rec
            })
            .map_err(|e| err("the recorder thread", e))?;
        match ready_rx.recv() {
            Ok(Ok(())) => Ok(Recorder { stop, handle }),
            Ok(Err(e)) => {
                let _ = handle.join();
                Err(e)
            }
            Err(_) => Err(err("the recorder thread", "it ended before it was ready")),
        }
    }

    /// Stops the thread (after a last drain) and returns what it recorded. The iceoryx2 port,
    /// service and node are dropped with the thread.
    pub fn stop(self) -> Recording {
        self.stop.store(true, Ordering::Relaxed);
        self.handle.join().unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use fuzzloop_protocol::plant_to_recorder::TELEMETRY_FLAG_HELD;

    fn sample(run_id: u64, seq: u64, flags: u32) -> Telemetry {
        let mut t = Telemetry {
            run_id,
            seq,
            t_plant_s: seq as f64 * 1e-3,
            n_states: 3,
            n_inputs: 1,
            flags,
            ..Default::default()
        };
        t.x[..3].copy_from_slice(&[seq as f64, 10.0 + seq as f64, 20.0]);
        t.v[0] = -1.0;
        t.u[0] = -0.5;
        t
    }

    #[test]
    fn recording_keeps_one_run_and_one_shape() {
        let mut r = Recording::new(100);
        r.take(&sample(7, 0, 0));
        r.take(&sample(8, 1, 0)); // another run
        let mut bad = sample(7, 1, 0);
        bad.x[1] = f64::NAN;
        r.take(&bad);
        let mut shape = sample(7, 2, 0);
        shape.n_states = 2;
        r.take(&shape);
        r.take(&sample(7, 3, TELEMETRY_FLAG_HELD));
        assert_eq!(
            (r.samples.len(), r.foreign, r.rejected, r.held()),
            (2, 1, 2, 1)
        );
        assert!(r.fits(&[3]) && !r.fits(&[2, 1]) && !r.fits(&[2]));
        let f = r.fault().unwrap();
        assert_eq!(
            (f.kind, f.count, f.first_tick),
            (FaultKind::DroppedSamples, 3, 0)
        );
        assert!(
            f.detail.contains("foreign_run 1, invalid 2"),
            "{}",
            f.detail
        );
    }

    /// Issue 14: a flood (many samples a tick, repeats, seq >= N) leaves at most N samples and
    /// room for no more; every dropped one is counted.
    #[test]
    fn a_flood_is_bounded_to_one_sample_per_tick_and_counted() {
        let n = 1000u64;
        let mut r = Recording::new(n);
        assert!(r.fault().is_none());
        let mut marked = sample(7, 0, 0);
        marked.x[0] = -99.5;
        let mut sent = 0u64;
        for k in 0..n {
            r.take(&sample(7, k, 0));
            for j in 0..200 {
                let mut d = sample(7, k, 0);
                d.x[0] = -99.5;
                r.take(&d); // a repeat of tick k
                r.take(&sample(7, n + k * 200 + j, 0)); // beyond the run
                sent += 2;
            }
        }
        r.take(&sample(7, u64::MAX, 0));
        r.take(&marked);
        sent += 2;
        assert_eq!(r.samples.len() as u64, n);
        assert!(
            r.samples.capacity() as u64 <= n,
            "room for {} samples, the run has {n} ticks",
            r.samples.capacity()
        );
        assert!(r.samples.iter().all(|s| s.x[0] != -99.5), "the first kept");
        assert_eq!(r.dropped(), sent);
        assert_eq!((r.out_of_run, r.duplicate), (200 * n + 1, 200 * n + 1));
        let f = r.fault().unwrap();
        assert_eq!((f.count, f.first_tick), (sent, 0));
        assert!(
            f.detail.contains(&format!(
                "out_of_run {}, duplicate {}",
                200 * n + 1,
                200 * n + 1
            )),
            "{}",
            f.detail
        );
        let p = r.plant_trace(&[3], None).unwrap();
        assert_eq!(p.len() as u64, n, "one row per tick");
        // A run of 0 ticks keeps nothing.
        let mut z = Recording::new(0);
        z.take(&sample(7, 0, 0));
        assert_eq!((z.samples.len(), z.out_of_run), (0, 1));
    }

    #[test]
    fn plant_trace_takes_y_from_the_controller_and_x_from_the_plant() {
        let mut r = Recording::new(3);
        for (seq, flags) in [(2, 0), (0, 0), (1, TELEMETRY_FLAG_HELD), (1, 0)] {
            r.take(&sample(7, seq, flags));
        }
        let ctl = Trace::read_csv(
            "seq,t,yr1,y1,xh11,xh12,xh13,v1\n0,0,0,0.25,0,0,0,-1\n2,0.002,0,2.5,0,0,0,-1\n"
                .as_bytes(),
            "mem",
        )
        .unwrap();
        let p = r.plant_trace(&[3], Some(&ctl)).unwrap();
        assert_eq!(
            p.columns(),
            ["seq", "t", "y1", "x11", "x12", "x13", "v1", "u1", "late"]
        );
        assert_eq!(p.len(), 3, "sorted by seq, the repeated seq 1 kept once");
        assert_eq!(r.duplicate, 1);
        assert_eq!(p.row(0), [0.0, 0.0, 0.25, 0.0, 10.0, 20.0, -1.0, -0.5, 0.0]);
        // seq 1: no controller row, y = x_{1,1}; the first sample of seq 1 was held.
        assert_eq!(
            p.row(1),
            [1.0, 0.001, 1.0, 1.0, 11.0, 20.0, -1.0, -0.5, 1.0]
        );
        assert_eq!(p.row(2)[2], 2.5);
        assert!(r.plant_trace(&[2, 1], Some(&ctl)).is_none());
        let t = r.telemetry_trace();
        assert_eq!(t.columns()[2..5], ["x1", "x2", "x3"]);
        assert_eq!(t.len(), 3, "the repeat of seq 1 was dropped");
    }

    /// Removes a test's iceoryx2 root and `/dev/shm` files, also when the test fails.
    struct Cleanup(std::path::PathBuf, String);

    impl Drop for Cleanup {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.0);
            for e in std::fs::read_dir("/dev/shm")
                .into_iter()
                .flatten()
                .flatten()
            {
                if e.file_name().to_string_lossy().starts_with(&self.1) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
    }

    #[test]
    fn the_recorder_receives_what_a_plant_publishes() {
        let tag = format!("{}", std::process::id());
        let root = std::env::temp_dir().join(format!("fzlrec-{tag}"));
        let prefix = format!("fzlrec_{tag}_");
        let _cleanup = Cleanup(root.clone(), prefix.clone());
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        let opts = Iceoryx2Options {
            prefix: Some(prefix),
            root: Some(format!("{}/", root.display())),
            ..Iceoryx2Options::new(&format!("rec-{tag}"))
        };
        let rec = Recorder::start(&opts, 1000).unwrap();
        {
            // A plant's telemetry publisher, as PROTOCOL.md sets it up.
            let node = opts.create_node("fuzzloop-test-plant").unwrap();
            let names = ServiceNames::new(&opts.loop_name).unwrap();
            let svc = services::TELEMETRY
                .apply(
                    node.service_builder(names.telemetry())
                        .publish_subscribe::<Telemetry>(),
                )
                .open_or_create()
                .unwrap();
            let publisher = svc.publisher_builder().create().unwrap();
            for k in 0..50 {
                publisher.send_copy(sample(9, k, 0)).unwrap();
            }
            // Samples still queued when their publisher goes are lost: a plant keeps its
            // telemetry publisher a moment after the last sample (PROTOCOL.md section 8).
            std::thread::sleep(Duration::from_millis(50));
        }
        let r = rec.stop();
        assert_eq!((r.run_id, r.samples.len()), (Some(9), 50));
        assert_eq!(r.samples[49].seq, 49);
    }
}
