//! The fault injector (issue 6): a test process that plays one side of a loop over real iceoryx2
//! shared memory and sends, besides the good samples, each kind of bad one.
//!
//! iceoryx2 allows one publisher per service (`max_publishers = 1`), so the injector must be the
//! only publisher of what it injects:
//! - [`FakeController`] is the controller of a loop whose plant is a real `plant-daemon`: it
//!   answers every `PlantOutput` with a good [`Command`] computed by a real
//!   [`Controller`](fuzzloop_law::Controller), and injects [`BadCommand`]s;
//! - [`FakePlant`] is the plant of a loop whose controller is a real `controller-daemon`: it
//!   ticks a real [`PlantSim`] on its own clock with the daemon's commands, and injects
//!   [`BadOutput`]s.
//!
//! Each bad kind knows the `rejected` reason the daemon must count it under
//! ([`BadCommand::reason`], [`BadOutput::reason`]); a late command is not a rejection (it is
//! counted as stale, [`BadCommand::Late`]). Every bad sample that carries a finite value carries
//! [`MARKER`], so that a test can prove it never reached the plant's integrator or the controller.

use fuzzloop_protocol::controller_to_plant::COMMAND_FLAGS_KNOWN;
use fuzzloop_protocol::handshake::{Expected, check_descriptor, hello};
use fuzzloop_protocol::plant_to_controller::{
    NO_SEQ, NO_TICK, OUTPUT_FLAG_LAST, OUTPUT_FLAGS_KNOWN,
};
use fuzzloop_protocol::{
    Command, ControllerHello, MAX_INPUTS, MAX_OUTPUTS, PlantDescriptor, PlantOutput, Telemetry,
};
use fuzzloop_rt::clock::monotonic_ns;
use fuzzloop_transport::iox::{Iceoryx2Controller, Iceoryx2Options, Iceoryx2Plant};
use fuzzloop_transport::{ControllerTransport, PlantTransport, TransportError};
use std::time::{Duration, Instant};

/// The value a bad sample carries where a finite number goes: a test checks that it never shows
/// up in a trace.
pub const MARKER: f64 = 123_456.75;

/// The kinds of bad command the injector sends a plant.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BadCommand {
    /// v_1 is NaN.
    NanV,
    /// v_1 is +inf.
    InfV,
    /// `n_inputs` = 0 (outside 1..=MAX_INPUTS).
    CountZero,
    /// `n_inputs` = MAX_INPUTS + 1.
    CountTooLarge,
    /// `n_inputs` in range but not the plant's.
    WrongCount,
    /// A flag bit the protocol does not define.
    UnknownFlag,
    /// Another run's id.
    ForeignRun,
    /// A tick 3 ahead of the current one: answers a tick never published.
    FutureSeq,
    /// A second command for a tick that already has one (sent after the good one).
    Duplicate,
    /// An answer to an earlier tick: stale, counted in the plant's `stale_commands`, not rejected.
    Late,
}

impl BadCommand {
    /// Every kind, in a fixed order.
    pub const ALL: [BadCommand; 10] = [
        BadCommand::NanV,
        BadCommand::InfV,
        BadCommand::CountZero,
        BadCommand::CountTooLarge,
        BadCommand::WrongCount,
        BadCommand::UnknownFlag,
        BadCommand::ForeignRun,
        BadCommand::FutureSeq,
        BadCommand::Duplicate,
        BadCommand::Late,
    ];

    /// The `rejected` reason of plant.json it must be counted under (`None` for
    /// [`BadCommand::Late`], which is stale, not rejected).
    pub fn reason(self) -> Option<&'static str> {
        Some(match self {
            BadCommand::NanV | BadCommand::InfV => "non_finite",
            BadCommand::CountZero | BadCommand::CountTooLarge => "count_out_of_range",
            BadCommand::WrongCount => "wrong_count",
            BadCommand::UnknownFlag => "unknown_flags",
            BadCommand::ForeignRun => "foreign_run",
            BadCommand::FutureSeq => "future_seq",
            BadCommand::Duplicate => "duplicate",
            BadCommand::Late => return None,
        })
    }

    /// Whether it goes out after the good command of its tick (a duplicate must, to be one);
    /// the others go before it, so that the plant meets them while it waits.
    pub fn after_good(self) -> bool {
        self == BadCommand::Duplicate
    }

    /// The bad command made from `good` (the good answer to the current tick).
    pub fn make(self, good: &Command) -> Command {
        let mut c = *good;
        let n = good.n_inputs as usize;
        c.v[..n].fill(MARKER);
        match self {
            BadCommand::NanV => c.v[0] = f64::NAN,
            BadCommand::InfV => c.v[0] = f64::INFINITY,
            BadCommand::CountZero => c.n_inputs = 0,
            BadCommand::CountTooLarge => c.n_inputs = MAX_INPUTS as u32 + 1,
            BadCommand::WrongCount => {
                c.n_inputs = if n > 1 { n as u32 - 1 } else { 2 };
                c.v[..c.n_inputs as usize].fill(MARKER);
            }
            BadCommand::UnknownFlag => c.flags = !COMMAND_FLAGS_KNOWN & (1 << 20),
            BadCommand::ForeignRun => c.run_id ^= 0x5a5a_5a5a,
            BadCommand::FutureSeq => c.seq += 3,
            BadCommand::Duplicate => {}
            BadCommand::Late => c.seq = c.seq.saturating_sub(2),
        }
        c
    }
}

/// The kinds of bad plant output the injector sends a controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BadOutput {
    /// y_1 is NaN.
    NanY,
    /// `t_plant_s` is -inf.
    InfTime,
    /// `n_outputs` = 0.
    CountZero,
    /// `n_outputs` = MAX_OUTPUTS + 1.
    CountTooLarge,
    /// `n_outputs` in range but not the controller's.
    WrongCount,
    /// A flag bit the protocol does not define.
    UnknownFlag,
    /// Another run's id.
    ForeignRun,
    /// The previous good sample again.
    Duplicate,
    /// A sample older than the previous good one.
    Old,
    /// A sequence number 5 ahead whose deadline did not advance with it.
    FutureSeq,
    /// Published, it says, one second from now.
    FutureTime,
}

impl BadOutput {
    /// Every kind, in a fixed order.
    pub const ALL: [BadOutput; 11] = [
        BadOutput::NanY,
        BadOutput::InfTime,
        BadOutput::CountZero,
        BadOutput::CountTooLarge,
        BadOutput::WrongCount,
        BadOutput::UnknownFlag,
        BadOutput::ForeignRun,
        BadOutput::Duplicate,
        BadOutput::Old,
        BadOutput::FutureSeq,
        BadOutput::FutureTime,
    ];

    /// The `rejected` reason of controller.json it must be counted under.
    pub fn reason(self) -> &'static str {
        match self {
            BadOutput::NanY | BadOutput::InfTime => "non_finite",
            BadOutput::CountZero | BadOutput::CountTooLarge => "count_out_of_range",
            BadOutput::WrongCount => "wrong_count",
            BadOutput::UnknownFlag => "unknown_flags",
            BadOutput::ForeignRun => "foreign_run",
            BadOutput::Duplicate => "duplicate",
            BadOutput::Old => "old",
            BadOutput::FutureSeq | BadOutput::FutureTime => "future",
        }
    }

    /// The bad sample, made from the good sample `good` of the current tick and the previous
    /// good samples `prev` (newest last; at least two).
    pub fn make(self, good: &PlantOutput, prev: &[PlantOutput]) -> PlantOutput {
        let mut y = *good;
        let n = good.n_outputs as usize;
        y.y[..n].fill(MARKER);
        match self {
            BadOutput::NanY => y.y[0] = f64::NAN,
            BadOutput::InfTime => y.t_plant_s = f64::NEG_INFINITY,
            BadOutput::CountZero => y.n_outputs = 0,
            BadOutput::CountTooLarge => y.n_outputs = MAX_OUTPUTS as u32 + 1,
            BadOutput::WrongCount => {
                y.n_outputs = if n > 1 { n as u32 - 1 } else { 2 };
                y.y[..y.n_outputs as usize].fill(MARKER);
            }
            BadOutput::UnknownFlag => y.flags = !OUTPUT_FLAGS_KNOWN & (1 << 20),
            BadOutput::ForeignRun => y.run_id ^= 0x5a5a_5a5a,
            BadOutput::Duplicate => {
                y = *prev.last().expect("a previous sample");
                y.y[..n].fill(MARKER);
            }
            BadOutput::Old => {
                y = prev[prev.len().saturating_sub(2)];
                y.y[..n].fill(MARKER);
            }
            BadOutput::FutureSeq => y.seq += 5,
            BadOutput::FutureTime => y.t_pub_ns = monotonic_ns() + 1_000_000_000,
        }
        y
    }
}

/// Polls `f` until it returns `Some` or `limit` passes.
fn poll<T>(
    limit: Duration,
    mut f: impl FnMut() -> Result<Option<T>, TransportError>,
) -> Result<Option<T>, TransportError> {
    let t0 = Instant::now();
    loop {
        if let Some(v) = f()? {
            return Ok(Some(v));
        }
        if t0.elapsed() > limit {
            return Ok(None);
        }
        std::hint::spin_loop();
    }
}

/// The injector as a loop's controller (the plant is a real `plant-daemon`).
pub struct FakeController {
    t: Iceoryx2Controller,
    /// The accepted descriptor.
    pub descriptor: PlantDescriptor,
    hello: ControllerHello,
}

impl FakeController {
    /// Opens the controller's end of the loop of `opts` (refused when another controller runs
    /// there) and waits up to `limit` for the plant's descriptor; accepts it if it matches
    /// `n` inputs/outputs and period `period_ns`.
    pub fn connect(
        opts: &Iceoryx2Options,
        n: u32,
        period_ns: u64,
        limit: Duration,
    ) -> Result<Self, String> {
        let mut t = Iceoryx2Controller::open(opts).map_err(|e| e.to_string())?;
        let d = poll(limit, || t.receive_descriptor())
            .map_err(|e| e.to_string())?
            .ok_or("no plant descriptor")?;
        let expected = Expected::new(n, n, period_ns);
        let result = check_descriptor(&d, &expected);
        let hello = hello(&d, &expected, 0xfa4e_c0de, &result);
        t.publish_hello(&hello).map_err(|e| e.to_string())?;
        result.map_err(|m| m.to_string())?;
        Ok(FakeController {
            t,
            descriptor: d,
            hello,
        })
    }

    /// The next plant output, waiting (spinning) at most `limit`. Answers a re-sent descriptor
    /// again meanwhile (the handshake's resend rule).
    pub fn next_output(&mut self, limit: Duration) -> Result<Option<PlantOutput>, TransportError> {
        let t0 = Instant::now();
        loop {
            if let Some(y) = self.t.receive_output()? {
                return Ok(Some(y));
            }
            if let Some(d) = self.t.receive_descriptor()?
                && d.run_id == self.descriptor.run_id
            {
                self.t.publish_hello(&self.hello)?;
            }
            if t0.elapsed() > limit {
                return Ok(None);
            }
            std::hint::spin_loop();
        }
    }

    /// The good answer to `y` with commands `v`.
    pub fn answer(&self, y: &PlantOutput, v: &[f64]) -> Command {
        let mut c = Command {
            run_id: y.run_id,
            seq: y.seq,
            t_recv_ns: monotonic_ns(),
            n_inputs: v.len() as u32,
            ..Default::default()
        };
        c.v[..v.len()].copy_from_slice(v);
        c
    }

    /// Publishes `c`, stamping `t_pub_ns`.
    pub fn send(&mut self, c: &Command) -> Result<(), TransportError> {
        let mut c = *c;
        c.t_pub_ns = monotonic_ns();
        self.t.publish_command(&c)
    }
}

/// The injector as a loop's plant (the controller is a real `controller-daemon`), on its own
/// clock: tick k is due at `start_ns + k·period`.
pub struct FakePlant {
    t: Iceoryx2Plant,
    /// The descriptor it announced.
    pub descriptor: PlantDescriptor,
    /// Tick 0's deadline.
    pub start_ns: u64,
}

impl FakePlant {
    /// Opens the plant's end of the loop of `opts` (refused when another plant runs there),
    /// publishes `descriptor` and waits up to `limit` for an accepting hello and the controller's
    /// subscriber. Tick 0 is then 20 ms away.
    pub fn connect(
        opts: &Iceoryx2Options,
        descriptor: PlantDescriptor,
        limit: Duration,
    ) -> Result<Self, String> {
        let mut t = Iceoryx2Plant::open(opts).map_err(|e| e.to_string())?;
        let e = |e: TransportError| e.to_string();
        t.publish_descriptor(&descriptor).map_err(e)?;
        let t0 = Instant::now();
        let mut last_resend = Instant::now();
        loop {
            if let Some(h) = t.receive_hello().map_err(e)?
                && h.run_id == descriptor.run_id
            {
                if !h.accepts(descriptor.run_id) {
                    return Err(format!("refused: {h:?}"));
                }
                break;
            }
            t.refresh().map_err(e)?;
            if last_resend.elapsed() > Duration::from_millis(100) {
                t.publish_descriptor(&descriptor).map_err(e)?;
                last_resend = Instant::now();
            }
            if t0.elapsed() > limit {
                return Err("no hello from the controller".into());
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        while !t.controller_connected().map_err(e)? {
            if t0.elapsed() > limit {
                return Err("the controller's subscriber never connected".into());
            }
            std::thread::sleep(Duration::from_micros(200));
        }
        Ok(FakePlant {
            t,
            descriptor,
            start_ns: monotonic_ns() + 20_000_000,
        })
    }

    /// Tick k's deadline.
    pub fn deadline_ns(&self, k: u64) -> u64 {
        self.start_ns + k * self.descriptor.period_ns
    }

    /// Sleeps (then spins) until `at_ns`.
    pub fn sleep_until(at_ns: u64) {
        loop {
            let now = monotonic_ns();
            if now >= at_ns {
                return;
            }
            let left = at_ns - now;
            if left > 200_000 {
                std::thread::sleep(Duration::from_nanos(left - 150_000));
            } else {
                std::hint::spin_loop();
            }
        }
    }

    /// The good sample of tick k with outputs `y` (t_pub_ns stamped at [`publish`](Self::publish)).
    pub fn output(&self, k: u64, y: &[f64], last: bool) -> PlantOutput {
        let mut s = PlantOutput {
            run_id: self.descriptor.run_id,
            seq: k,
            t_plant_s: k as f64 * self.descriptor.period_ns as f64 * 1e-9,
            deadline_ns: self.deadline_ns(k),
            n_outputs: y.len() as u32,
            flags: if last { OUTPUT_FLAG_LAST } else { 0 },
            // This fake plant does not say what it applied: none, one episode from tick 0.
            n_inputs: y.len() as u32,
            applied_seq: NO_SEQ,
            episode_start: if k == 0 { NO_TICK } else { 0 },
            ..Default::default()
        };
        s.y[..y.len()].copy_from_slice(y);
        s
    }

    /// Publishes `y`; a `t_pub_ns` of 0 is stamped with the clock now.
    pub fn publish(&mut self, y: &PlantOutput) -> Result<(), TransportError> {
        let mut y = *y;
        if y.t_pub_ns == 0 {
            y.t_pub_ns = monotonic_ns();
        }
        self.t.publish_output(&y)
    }

    /// Publishes a telemetry sample (the recorder of `run --plant external` takes it).
    pub fn publish_telemetry(&mut self, t: &Telemetry) -> Result<(), TransportError> {
        self.t.publish_telemetry(t)
    }

    /// Waits (spinning) until `until_ns` for the command answering `seq`; every command received
    /// meanwhile is also returned in `seen`.
    pub fn command_for(
        &mut self,
        seq: u64,
        until_ns: u64,
        seen: &mut Vec<Command>,
    ) -> Result<Option<Command>, TransportError> {
        loop {
            while let Some(c) = self.t.receive_command()? {
                seen.push(c);
                if c.seq == seq && c.run_id == self.descriptor.run_id {
                    return Ok(Some(c));
                }
            }
            if monotonic_ns() >= until_ns {
                return Ok(None);
            }
            std::hint::spin_loop();
        }
    }
}

/// Example 1's plant (`PlantSim` at `period_ns`) and a [`FakePlant`] connected with its
/// descriptor: run `run_id`, command budget T/2, watchdog `k`, `lockstep` or not, waiting at most
/// `limit` for the controller's hello. The injectors' common set-up.
pub fn example1_fake_plant(
    opts: &Iceoryx2Options,
    run_id: u64,
    period_ns: u64,
    k: u32,
    lockstep: bool,
    limit: Duration,
) -> Result<(FakePlant, fuzzloop_models::PlantSim), String> {
    let plant = fuzzloop_tools::sim::build_loop(&crate::example(1).file, period_ns as f64 / 1e9)
        .map_err(|e| e.to_string())?
        .plant;
    let d = fuzzloop_node::plant_end::descriptor(
        plant.model().name(),
        plant.orders(),
        run_id,
        period_ns,
        period_ns / 2,
        k,
        lockstep,
    )
    .map_err(|e| e.to_string())?;
    Ok((FakePlant::connect(opts, d, limit)?, plant))
}
