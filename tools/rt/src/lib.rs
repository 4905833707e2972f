//! fuzzloop's loop machinery, written once and shared by both daemons and the `fuzzloop` tool.
//!
//! Pure Rust on libc: no iceoryx2, no nalgebra. Nothing called per tick allocates.
//!
//! - [`clock`]: the [`Clock`](clock::Clock) trait, the real `CLOCK_MONOTONIC`
//!   ([`MonotonicClock`](clock::MonotonicClock), [`monotonic_ns`](clock::monotonic_ns), the timestamp
//!   written into samples) and a [`MockClock`](clock::MockClock) for tests.
//! - [`ticker`]: the drift-free [`Ticker`](ticker::Ticker) (deadline k = start + k·T) with its named
//!   [`OverrunPolicy`](ticker::OverrunPolicy), documented with timing diagrams.
//! - [`wait`]: hybrid waits — sleep until shortly before an instant, then spin — for the ticker's
//!   deadlines and, with [`SpinWait`](wait::SpinWait), for samples that are expected at a time
//!   (the `predict` wait strategy, the plant's command wait).
//! - [`affinity`]: [`pin_to_core`](affinity::pin_to_core), opt-in SCHED_FIFO and mlockall
//!   ([`apply_rt`](affinity::apply_rt), which reports refusals instead of failing) and the report's
//!   `rt` object ([`RtReport`](affinity::RtReport)).
//! - [`latency`]: pre-sized histograms that cannot resize, per-phase raw buffers, HdrHistogram
//!   interval logs, and [`Percentiles`](latency::Percentiles) (the report's `P`).
//! - [`shutdown`]: SIGINT/SIGTERM set a flag the loop checks each tick.
//! - [`duration`]: the `1ms` / `20s` syntax of periods and durations.
//! - [`config`]: the config file's shape and the [`config::ConfigError`] every section reports with.
//! - [`error`]: [`RtError`], the error of everything above but the config.
//! - [`builtin`]: the built-in configs `--example N` runs (`configs/example1.toml` ..).
//! - [`status`]: the once-a-second `status {..}` line, stored by the loop thread in atomics and
//!   printed by a thread of its own.
//! - [`pm_qos`]: the CPU wake-up latency request held on `/dev/cpu_dma_latency` while a loop
//!   runs (`loop.pm_qos_us`).
//! - [`process`]: the process's CPU time (`getrusage`) and random ids (`/dev/urandom`).
//!
//! # Example
//!
//! The shape of a daemon's loop: set-up first (pin, RT settings, then allocate), then the ticker
//! loop that only reads the clock, records into pre-sized buffers and checks the shutdown flag,
//! then the logs, written after the loop.
//!
//! ```
//! use fuzzloop_rt::affinity::{apply_rt, available_cores, pin_to_core, RtReport};
//! use fuzzloop_rt::clock::{Clock, MonotonicClock};
//! use fuzzloop_rt::latency::{IntervalLogOptions, LatencySet, DEFAULT_MAX_NS};
//! use fuzzloop_rt::shutdown::Shutdown;
//! use fuzzloop_rt::ticker::{OverrunPolicy, Ticker};
//!
//! # fn main() -> Result<(), fuzzloop_rt::RtError> {
//! let period_ns = 1_000_000; // run.period = "1ms"
//! let ticks = 20; // run.duration / run.period
//! let spin_window_ns = 50_000; // loop.spin_window = "50us"
//!
//! // 1. Pin, then ask for the RT settings (opt-in; refusals are reported, not fatal).
//! let core = available_cores()[0];
//! pin_to_core(core)?;
//! let granted = apply_rt(None, false); // loop.fifo_priority, loop.mlockall
//! let rt = RtReport::new(vec![core], &granted);
//! let stop = Shutdown::install()?;
//!
//! // 2. Allocate everything the loop touches (after mlockall, so it is locked too).
//! let mut latency = LatencySet::new(&["wake", "control_delay"], DEFAULT_MAX_NS, ticks)?;
//! let wake = latency.id("wake").expect("named above");
//!
//! // 3. The loop: drift-free deadlines, hybrid wait, record, check the flag.
//! let clock = MonotonicClock::new();
//! let start_ns = clock.now_ns() + 2 * period_ns;
//! let mut ticker = Ticker::new(start_ns, period_ns, OverrunPolicy::Skip)?;
//! while ticker.ticks() < ticks as u64 && !stop.requested() {
//!     let tick = ticker.wait(&clock, spin_window_ns);
//!     latency.record(wake, tick.deadline_ns, tick.lateness_ns());
//!     // ... publish y_k, wait for the command, integrate (tick.skipped + 1) periods ...
//! }
//!
//! // 4. After the loop: summaries and the HdrHistogram interval log.
//! let mut log = Vec::new(); // or latency.write_interval_log_file("plant.hlog".as_ref(), ..)
//! latency.write_interval_log(&mut log, &IntervalLogOptions::new(start_ns))?;
//! let summary = latency.percentiles();
//! assert_eq!(summary["wake"].count, ticker.ticks());
//! println!("overruns {}, rt {:?}", ticker.overruns(), rt);
//! # Ok(())
//! # }
//! ```

pub mod affinity;
pub mod alloc_count;
pub mod builtin;
pub mod clock;
pub mod config;
pub mod duration;
pub mod error;
pub mod exit;
pub mod latency;
pub mod limits;
pub mod memory;
pub mod out_dir;
pub mod pm_qos;
pub mod process;
pub mod shutdown;
pub mod space;
pub mod status;
pub mod ticker;
pub mod wait;

pub use error::RtError;
