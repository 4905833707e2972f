//! `--inject SPEC` (contract.md, Additions): the faults a run injects on purpose, parsed once, and
//! the per-tick schedule every runner reads the same way.
//!
//! SPEC is a comma-separated list of items:
//!
//! | item | meaning |
//! |---|---|
//! | `stall-plant@T+D` | from t = T for D the plant publishes no sample and reads no command |
//! | `stall-controller@T+D` | the controller answers nothing from t = T for D |
//! | `drop-y=P`, `drop-v=P` | drop each output sample (resp. command) with probability P, 0 ≤ P < 1 |
//! | `delay-y=D`, `delay-v=D` | deliver each output sample (resp. command) D later |
//! | `jitter-y=D`, `jitter-v=D` | add a uniformly random extra delay in [0, D] to each |
//! | `seed=N` | the seed of every random item (default 0) |
//!
//! A bad item is refused naming the item. The schedule is a pure function of (spec, period, tick):
//! a stall covers the ticks k whose t_k = k·T lies in [T, T + D); a random draw for tick k is a
//! hash of (seed, item, k), not a stream, so two processes (the two daemons of a lockstep run) and
//! `sim` draw the same faults for the same tick whatever order they ask in.

use std::time::Duration;

use fuzzloop_rt::duration::{format_duration, parse_duration};

/// A window of ticks [start, end) (a stall).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TickWindow {
    /// The first tick in the window.
    pub start: u64,
    /// The first tick after it.
    pub end: u64,
}

impl TickWindow {
    /// Whether tick k is in the window.
    pub fn contains(&self, k: u64) -> bool {
        (self.start..self.end).contains(&k)
    }
}

/// One item of a SPEC.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Item {
    /// `stall-plant@T+D`.
    StallPlant {
        /// T.
        at: Duration,
        /// D.
        length: Duration,
    },
    /// `stall-controller@T+D`.
    StallController {
        /// T.
        at: Duration,
        /// D.
        length: Duration,
    },
    /// `drop-y=P`.
    DropY(f64),
    /// `drop-v=P`.
    DropV(f64),
    /// `delay-y=D`.
    DelayY(Duration),
    /// `delay-v=D`.
    DelayV(Duration),
    /// `jitter-y=D`.
    JitterY(Duration),
    /// `jitter-v=D`.
    JitterV(Duration),
    /// `seed=N`.
    Seed(u64),
}

impl Item {
    /// The item's name as the grammar writes it (`stall-plant`, `drop-y`, ...).
    pub fn name(&self) -> &'static str {
        match self {
            Item::StallPlant { .. } => "stall-plant",
            Item::StallController { .. } => "stall-controller",
            Item::DropY(_) => "drop-y",
            Item::DropV(_) => "drop-v",
            Item::DelayY(_) => "delay-y",
            Item::DelayV(_) => "delay-v",
            Item::JitterY(_) => "jitter-y",
            Item::JitterV(_) => "jitter-v",
            Item::Seed(_) => "seed",
        }
    }

    /// The item written back in the grammar (`stall-plant@4s+30ms`).
    pub fn text(&self) -> String {
        let d = format_duration;
        match *self {
            Item::StallPlant { at, length } | Item::StallController { at, length } => {
                format!("{}@{}+{}", self.name(), fmt_at(at), d(length))
            }
            Item::DropY(p) | Item::DropV(p) => format!("{}={p}", self.name()),
            Item::DelayY(x) | Item::DelayV(x) | Item::JitterY(x) | Item::JitterV(x) => {
                format!("{}={}", self.name(), d(x))
            }
            Item::Seed(n) => format!("seed={n}"),
        }
    }

    /// A stall's ticks at `period`: those whose t_k = k·T lies in [T, T + D). `None` for the
    /// other items.
    pub fn window(&self, period: Duration) -> Option<TickWindow> {
        let p = period.as_nanos().max(1);
        let tick = |d: Duration| d.as_nanos().div_ceil(p) as u64;
        match *self {
            Item::StallPlant { at, length } | Item::StallController { at, length } => {
                Some(TickWindow {
                    start: tick(at),
                    end: tick(at + length),
                })
            }
            _ => None,
        }
    }

    /// The item's size in SI units (seconds, or a probability), for sweeps and reports.
    pub fn size(&self) -> f64 {
        match *self {
            Item::StallPlant { length, .. } | Item::StallController { length, .. } => {
                length.as_secs_f64()
            }
            Item::DropY(p) | Item::DropV(p) => p,
            Item::DelayY(x) | Item::DelayV(x) | Item::JitterY(x) | Item::JitterV(x) => {
                x.as_secs_f64()
            }
            Item::Seed(n) => n as f64,
        }
    }
}

/// `0s` is a valid onset (the grammar's durations are positive elsewhere).
fn fmt_at(at: Duration) -> String {
    if at.is_zero() {
        "0s".into()
    } else {
        format_duration(at)
    }
}

/// A refused SPEC: the item and what is wrong.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("--inject: `{item}`: {reason}")]
pub struct InjectError {
    /// The item as written.
    pub item: String,
    /// What is wrong and what would be right.
    pub reason: String,
}

/// `--inject`'s value parser for clap (every command that takes it): a bad item is refused
/// naming it (exit 2).
pub fn parse_arg(text: &str) -> Result<InjectSpec, String> {
    InjectSpec::parse(text).map_err(|e| format!("`{}`: {}", e.item, e.reason))
}

fn refuse(item: &str, reason: impl Into<String>) -> InjectError {
    InjectError {
        item: item.to_string(),
        reason: reason.into(),
    }
}

/// A parsed `--inject` SPEC.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct InjectSpec {
    items: Vec<Item>,
    seed: u64,
}

const GRAMMAR: &str = "items are stall-plant@T+D, stall-controller@T+D, drop-y=P, drop-v=P, \
                       delay-y=D, delay-v=D, jitter-y=D, jitter-v=D, seed=N (e.g. stall-plant@4s+30ms,drop-y=0.05)";

impl InjectSpec {
    /// Parses a SPEC (see the module docs). An empty SPEC injects nothing.
    pub fn parse(text: &str) -> Result<Self, InjectError> {
        let mut spec = InjectSpec::default();
        for raw in text.split(',') {
            let item = raw.trim();
            if item.is_empty() {
                if text.trim().is_empty() {
                    continue;
                }
                return Err(refuse(raw, format!("an empty item; {GRAMMAR}")));
            }
            let parsed = parse_item(item)?;
            if let Item::Seed(n) = parsed {
                if spec.items.iter().any(|i| matches!(i, Item::Seed(_))) {
                    return Err(refuse(item, "seed is given twice"));
                }
                spec.seed = n;
            } else if !matches!(
                parsed,
                Item::StallPlant { .. } | Item::StallController { .. }
            ) && spec.items.iter().any(|i| i.name() == parsed.name())
            {
                return Err(refuse(item, format!("{} is given twice", parsed.name())));
            }
            spec.items.push(parsed);
        }
        Ok(spec)
    }

    /// The items, seed included, in the order given.
    pub fn items(&self) -> &[Item] {
        &self.items
    }

    /// Whether nothing is injected.
    pub fn is_empty(&self) -> bool {
        self.items.iter().all(|i| matches!(i, Item::Seed(_)))
    }

    /// The seed of the random items.
    pub fn seed(&self) -> u64 {
        self.seed
    }

    /// Whether any item delays or jitters a sample or a command (`delay-*`, `jitter-*`).
    pub fn has_delays(&self) -> bool {
        self.items.iter().any(|i| {
            matches!(
                i,
                Item::DelayY(_) | Item::DelayV(_) | Item::JitterY(_) | Item::JitterV(_)
            )
        })
    }

    /// The spec written back (`stall-plant@4s+30ms,seed=3`).
    pub fn text(&self) -> String {
        self.items
            .iter()
            .map(Item::text)
            .collect::<Vec<_>>()
            .join(",")
    }

    /// The per-tick schedule at period `period`.
    pub fn schedule(&self, period: Duration) -> Schedule {
        let mut s = Schedule {
            seed: self.seed,
            period_s: period.as_secs_f64(),
            ..Schedule::default()
        };
        for item in &self.items {
            match *item {
                Item::StallPlant { .. } => s.stall_plant.extend(item.window(period)),
                Item::StallController { .. } => s.stall_controller.extend(item.window(period)),
                Item::DropY(p) => s.drop_y = p,
                Item::DropV(p) => s.drop_v = p,
                Item::DelayY(d) => s.delay_y_s = d.as_secs_f64(),
                Item::DelayV(d) => s.delay_v_s = d.as_secs_f64(),
                Item::JitterY(d) => s.jitter_y_s = d.as_secs_f64(),
                Item::JitterV(d) => s.jitter_v_s = d.as_secs_f64(),
                Item::Seed(_) => {}
            }
        }
        s
    }
}

fn parse_item(item: &str) -> Result<Item, InjectError> {
    if let Some((name, rest)) = item.split_once('@') {
        let (at, length) = rest.split_once('+').ok_or_else(|| {
            refuse(
                item,
                format!("a stall is written {name}@T+D, e.g. {name}@4s+30ms"),
            )
        })?;
        let at = if at.trim() == "0" || at.trim() == "0s" {
            Duration::ZERO
        } else {
            parse_duration(at).map_err(|e| refuse(item, format!("the onset: {e}")))?
        };
        let length =
            parse_duration(length).map_err(|e| refuse(item, format!("the length: {e}")))?;
        return match name {
            "stall-plant" => Ok(Item::StallPlant { at, length }),
            "stall-controller" => Ok(Item::StallController { at, length }),
            _ => Err(refuse(item, format!("`{name}@` is not a stall; {GRAMMAR}"))),
        };
    }
    let (name, value) = item
        .split_once('=')
        .ok_or_else(|| refuse(item, format!("not an item; {GRAMMAR}")))?;
    let duration = || parse_duration(value).map_err(|e| refuse(item, e.to_string()));
    let probability = || {
        let p: f64 = value
            .trim()
            .parse()
            .map_err(|_| refuse(item, "P must be a number in [0, 1)"))?;
        if (0.0..1.0).contains(&p) {
            Ok(p)
        } else {
            Err(refuse(item, format!("P must be in [0, 1), got {p}")))
        }
    };
    Ok(match name.trim() {
        "drop-y" => Item::DropY(probability()?),
        "drop-v" => Item::DropV(probability()?),
        "delay-y" => Item::DelayY(duration()?),
        "delay-v" => Item::DelayV(duration()?),
        "jitter-y" => Item::JitterY(duration()?),
        "jitter-v" => Item::JitterV(duration()?),
        "seed" => Item::Seed(
            value
                .trim()
                .parse()
                .map_err(|_| refuse(item, "N must be a whole number >= 0"))?,
        ),
        other => return Err(refuse(item, format!("`{other}` is not an item; {GRAMMAR}"))),
    })
}

/// The faults of each tick, at one period: what every runner (sim, the daemons in lockstep and in
/// real time) asks per tick. Queries allocate nothing.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Schedule {
    seed: u64,
    period_s: f64,
    stall_plant: Vec<TickWindow>,
    stall_controller: Vec<TickWindow>,
    drop_y: f64,
    drop_v: f64,
    delay_y_s: f64,
    delay_v_s: f64,
    jitter_y_s: f64,
    jitter_v_s: f64,
}

/// The random draws' streams (one per item).
#[derive(Clone, Copy)]
enum Stream {
    DropY = 1,
    DropV = 2,
    JitterY = 3,
    JitterV = 4,
}

impl Schedule {
    /// Whether the plant is stalled at tick k (publishes nothing, reads nothing).
    pub fn plant_stalled(&self, k: u64) -> bool {
        self.stall_plant.iter().any(|w| w.contains(k))
    }

    /// Whether the controller is stalled at tick k (answers nothing).
    pub fn controller_stalled(&self, k: u64) -> bool {
        self.stall_controller.iter().any(|w| w.contains(k))
    }

    /// Whether output sample k is dropped.
    pub fn drop_y(&self, k: u64) -> bool {
        self.drop_y > 0.0 && self.uniform(Stream::DropY, k) < self.drop_y
    }

    /// Whether the command answering sample k is dropped.
    pub fn drop_v(&self, k: u64) -> bool {
        self.drop_v > 0.0 && self.uniform(Stream::DropV, k) < self.drop_v
    }

    /// The extra delay of output sample k, s (delay-y plus its jitter).
    pub fn y_delay_s(&self, k: u64) -> f64 {
        self.delay_y_s + self.jitter_y_s * self.uniform(Stream::JitterY, k)
    }

    /// The extra delay of the command answering sample k, s (delay-v plus its jitter).
    pub fn v_delay_s(&self, k: u64) -> f64 {
        self.delay_v_s + self.jitter_v_s * self.uniform(Stream::JitterV, k)
    }

    /// Whether nothing is injected at any tick.
    pub fn is_empty(&self) -> bool {
        self.stall_plant.is_empty()
            && self.stall_controller.is_empty()
            && self.drop_y == 0.0
            && self.drop_v == 0.0
            && self.delay_y_s == 0.0
            && self.delay_v_s == 0.0
            && self.jitter_y_s == 0.0
            && self.jitter_v_s == 0.0
    }

    /// The end (first tick after) of the plant stall covering tick k, if one does: where the
    /// windows overlap or touch, the end of the whole run of stalled ticks.
    pub fn plant_stall_end(&self, k: u64) -> Option<u64> {
        stall_end(&self.stall_plant, k)
    }

    /// The end of the controller stall covering tick k, as [`Schedule::plant_stall_end`].
    pub fn controller_stall_end(&self, k: u64) -> Option<u64> {
        stall_end(&self.stall_controller, k)
    }

    /// Whether the command answering sample k arrives at or after the plant's deadline `deadline_s`
    /// after t_k (its delays: `delay-y`, `delay-v` and their jitters), so that it is late.
    pub fn command_late(&self, k: u64, deadline_s: f64) -> bool {
        self.y_delay_s(k) + self.v_delay_s(k) >= deadline_s
    }

    /// The longest any command can take from t_k to the plant, s: `delay-y` + `delay-v` and
    /// both jitters at their maximum.
    pub fn max_delay_s(&self) -> f64 {
        self.delay_y_s + self.delay_v_s + self.jitter_y_s + self.jitter_v_s
    }

    /// Whether the command answering sample i has reached the plant by tick k's deadline,
    /// t_k + `deadline_s` (k >= i): its delays are below (k − i)·T + `deadline_s`. For k = i this
    /// is `!command_late(i, deadline_s)`.
    pub fn arrived_by(&self, i: u64, k: u64, deadline_s: f64) -> bool {
        self.y_delay_s(i) + self.v_delay_s(i) < (k - i) as f64 * self.period_s + deadline_s
    }

    /// The stall windows of the plant.
    pub fn plant_stalls(&self) -> &[TickWindow] {
        &self.stall_plant
    }

    /// The stall windows of the controller.
    pub fn controller_stalls(&self) -> &[TickWindow] {
        &self.stall_controller
    }

    /// The period the schedule is for, s.
    pub fn period_s(&self) -> f64 {
        self.period_s
    }

    /// A draw in [0, 1) for (seed, stream, k): splitmix64 of their mix.
    fn uniform(&self, stream: Stream, k: u64) -> f64 {
        let mut z = self
            .seed
            .wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add((stream as u64).wrapping_mul(0xD1B5_4A32_D192_ED03))
            .wrapping_add(k.wrapping_mul(0x8CB9_2BA7_2F3D_8DD7));
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        (z >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// `loop.late_policy = "apply-next"`: the commands in flight and the rule that picks the one the
/// plant applies at tick k, shared by virtual time (`fuzzloop sim`) and plant-daemon's lockstep
/// loop so that both apply the same command from the same schedule.
///
/// The rule: at each tick k at which it is not stalled, the plant applies the newest command c_i
/// (the answer to sample i) that
/// - was delivered (answered and not lost),
/// - has arrived by tick k's deadline t_k + `command_deadline`·T ([`Schedule::arrived_by`]),
/// - is newer than the command it applied last (i > the last applied i), and
/// - is at most H ticks old, k − i <= H, with H = ⌈[`Schedule::max_delay_s`] / T⌉ + 1: no
///   command can be in flight longer, so an older one has been applied or superseded already,
///   unless it arrived while the plant was stalled, and then it is stale.
///
/// If there is none, the plant holds its previous command (a miss for the watchdog). With no
/// delay every c_k arrives on time and this is the discard rule's "apply c_k". With delays over a
/// whole period, c_k arrives at a later tick and applies there if nothing newer has arrived by
/// then: under a steady total delay d >= `command_deadline`·T the plant applies c_{k−j} at tick
/// k, j = ⌊(d − `command_deadline`·T)/T⌋ + 1.
/// Everything is allocated in [`LateQueue::new`].
#[derive(Debug, Clone)]
pub struct LateQueue {
    n: usize,
    horizon: u64,
    /// The tick each slot holds (`u64::MAX`: empty) and its command.
    ticks: Vec<u64>,
    v: Vec<f64>,
    last_applied: Option<u64>,
}

impl LateQueue {
    /// A queue for commands of `n` inputs under `sched`.
    pub fn new(n: usize, sched: &Schedule) -> Self {
        let horizon = if sched.period_s > 0.0 {
            (sched.max_delay_s() / sched.period_s).ceil() as u64 + 1
        } else {
            1
        };
        let slots = horizon as usize + 1;
        LateQueue {
            n,
            horizon,
            ticks: vec![u64::MAX; slots],
            v: vec![0.0; slots * n],
            last_applied: None,
        }
    }

    /// H, the oldest a command can be and still apply, in ticks.
    pub fn horizon(&self) -> u64 {
        self.horizon
    }

    /// The command answering sample k was delivered (it will reach the plant after its delays).
    pub fn push(&mut self, k: u64, v: &[f64]) {
        let slot = (k % self.ticks.len() as u64) as usize;
        self.ticks[slot] = k;
        self.v[slot * self.n..(slot + 1) * self.n].copy_from_slice(&v[..self.n]);
    }

    /// The command the plant applies at tick k by the rule above, copied into `v`; its sample's
    /// tick, or `None` (hold). `deadline_s` is `command_deadline`·T.
    pub fn pick(
        &mut self,
        sched: &Schedule,
        k: u64,
        deadline_s: f64,
        v: &mut [f64],
    ) -> Option<u64> {
        let oldest = k.saturating_sub(self.horizon);
        let oldest = self.last_applied.map_or(oldest, |l| oldest.max(l + 1));
        let len = self.ticks.len() as u64;
        let i = (oldest..=k)
            .rev()
            .find(|&i| self.ticks[(i % len) as usize] == i && sched.arrived_by(i, k, deadline_s))?;
        let slot = (i % len) as usize;
        v[..self.n].copy_from_slice(&self.v[slot * self.n..(slot + 1) * self.n]);
        self.last_applied = Some(i);
        Some(i)
    }
}

/// The longest a real-time delay line holds a command, in ticks: `--inject` delays (with their
/// jitter) of more periods than this are refused outside lockstep (the line is allocated up
/// front, so that the loop allocates nothing per tick).
pub const MAX_REAL_DELAY_TICKS: u64 = 1000;

/// plant-daemon's real-time delay line (`--inject delay-*`, `jitter-*`, and
/// `loop.late_policy = "apply-next"` without `--lockstep`): the commands received, each with the
/// instant it is released to the plant (its receipt plus its injected delays,
/// [`Schedule::y_delay_s`] + [`Schedule::v_delay_s`]), and the rule that picks the one applied at
/// tick k. It is [`LateQueue`]'s rule with the real release instant in place of the virtual
/// arrival: the newest command released before tick k's deadline, newer than the last applied,
/// at most H ticks old. H is [`LateQueue`]'s plus one, so that a command the real transport made a
/// tick late on top of its injected delay still applies. Everything is allocated in
/// [`ReleaseQueue::new`].
#[derive(Debug, Clone)]
pub struct ReleaseQueue {
    n: usize,
    horizon: u64,
    /// Per slot: the tick it holds (`u64::MAX`: empty), its release and publish instants, ns.
    ticks: Vec<u64>,
    release_ns: Vec<u64>,
    pub_ns: Vec<u64>,
    v: Vec<f64>,
    last_applied: Option<u64>,
}

impl ReleaseQueue {
    /// A line for commands of `n` inputs under `sched`. `None` when its delays are longer than
    /// [`MAX_REAL_DELAY_TICKS`] periods.
    pub fn new(n: usize, sched: &Schedule) -> Option<Self> {
        let late = LateQueue::new(n, sched);
        let horizon = late.horizon() + 1;
        if horizon > MAX_REAL_DELAY_TICKS + 2 {
            return None;
        }
        let slots = horizon as usize + 1;
        Some(ReleaseQueue {
            n,
            horizon,
            ticks: vec![u64::MAX; slots],
            release_ns: vec![0; slots],
            pub_ns: vec![0; slots],
            v: vec![0.0; slots * n],
            last_applied: None,
        })
    }

    /// H, the oldest a command can be and still apply, in ticks.
    pub fn horizon(&self) -> u64 {
        self.horizon
    }

    /// The command answering sample k, published at `pub_ns`, is released at `release_ns`.
    pub fn push(&mut self, k: u64, release_ns: u64, pub_ns: u64, v: &[f64]) {
        let slot = (k % self.ticks.len() as u64) as usize;
        self.ticks[slot] = k;
        self.release_ns[slot] = release_ns;
        self.pub_ns[slot] = pub_ns;
        self.v[slot * self.n..(slot + 1) * self.n].copy_from_slice(&v[..self.n]);
    }

    /// The release instant of the command answering sample k, if it is in the line.
    pub fn release_of(&self, k: u64) -> Option<u64> {
        let slot = (k % self.ticks.len() as u64) as usize;
        (self.ticks[slot] == k).then_some(self.release_ns[slot])
    }

    /// The command applied at tick k whose deadline is `due_ns`, copied into `v`: with
    /// `newest_only` (the discard rule) only the answer to k, else (`apply-next`) the newest
    /// released before `due_ns`, newer than the last applied and at most H ticks old. Returns its
    /// tick, release and publish instants; `None`: hold.
    pub fn pick(
        &mut self,
        k: u64,
        due_ns: u64,
        newest_only: bool,
        v: &mut [f64],
    ) -> Option<(u64, u64, u64)> {
        let oldest = if newest_only {
            k
        } else {
            k.saturating_sub(self.horizon)
        };
        let oldest = self.last_applied.map_or(oldest, |l| oldest.max(l + 1));
        let len = self.ticks.len() as u64;
        let i = (oldest..=k).rev().find(|&i| {
            let s = (i % len) as usize;
            self.ticks[s] == i && self.release_ns[s] < due_ns
        })?;
        let s = (i % len) as usize;
        v[..self.n].copy_from_slice(&self.v[s * self.n..(s + 1) * self.n]);
        self.last_applied = Some(i);
        Some((i, self.release_ns[s], self.pub_ns[s]))
    }
}

/// The end of the run of stalled ticks (windows `w`) that covers tick k.
fn stall_end(w: &[TickWindow], k: u64) -> Option<u64> {
    let mut end = w.iter().filter(|s| s.contains(k)).map(|s| s.end).max()?;
    // Windows that overlap or touch the run extend it.
    while let Some(e) = w
        .iter()
        .filter(|s| s.start <= end && s.end > end)
        .map(|s| s.end)
        .max()
    {
        end = e;
    }
    Some(end)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_item_parses_and_writes_back() {
        let text = "stall-plant@4s+30ms,stall-controller@0s+5ms,drop-y=0.05,drop-v=0.01,\
                    delay-y=2ms,delay-v=500us,jitter-y=1ms,jitter-v=100us,seed=7";
        let s = InjectSpec::parse(text).unwrap();
        assert_eq!(s.items().len(), 9);
        assert_eq!(s.seed(), 7);
        assert_eq!(InjectSpec::parse(&s.text()).unwrap(), s);
        assert!(InjectSpec::parse("").unwrap().is_empty());
        assert!(InjectSpec::parse("seed=3").unwrap().is_empty());
    }

    #[test]
    fn a_bad_item_is_refused_by_name() {
        for bad in [
            "stall-plant@4s",
            "stall-plant@4s+0ms",
            "stall-plant@4+30ms",
            "stall-plant@-1s+30ms",
            "stall-pump@4s+30ms",
            "drop-y=1",
            "drop-y=-0.1",
            "drop-y=NaN",
            "drop-y=x",
            "delay-v=3",
            "jitter-y=-1ms",
            "seed=-1",
            "seed=1.5",
            "frobnicate=3",
            "drop-y",
            "drop-y=0.1,drop-y=0.2",
            "seed=1,seed=2",
            "drop-y=0.1,,seed=2",
        ] {
            let e = InjectSpec::parse(bad).unwrap_err();
            assert!(bad.contains(&e.item), "{bad}: {e}");
            assert!(e.to_string().starts_with("--inject: `"), "{e}");
        }
    }

    #[test]
    fn stalls_cover_the_ticks_of_their_window() {
        let s = InjectSpec::parse("stall-plant@4s+30ms,stall-controller@1ms+2500us")
            .unwrap()
            .schedule(Duration::from_millis(1));
        assert_eq!(
            s.plant_stalls(),
            &[TickWindow {
                start: 4000,
                end: 4030
            }]
        );
        assert!(!s.plant_stalled(3999) && s.plant_stalled(4000) && s.plant_stalled(4029));
        assert!(!s.plant_stalled(4030));
        // t_k in [1 ms, 3.5 ms): ticks 1, 2, 3.
        assert_eq!(s.controller_stalls(), &[TickWindow { start: 1, end: 4 }]);
        assert_eq!(s.plant_stall_end(4000), Some(4030));
        assert_eq!(s.plant_stall_end(4029), Some(4030));
        assert_eq!(s.plant_stall_end(4030), None);
        assert_eq!(s.controller_stall_end(2), Some(4));
        assert!(!s.is_empty() && Schedule::default().is_empty());
    }

    #[test]
    fn overlapping_or_touching_stalls_end_together() {
        let s =
            InjectSpec::parse("stall-plant@10ms+5ms,stall-plant@15ms+5ms,stall-plant@12ms+20ms")
                .unwrap()
                .schedule(Duration::from_millis(1));
        assert_eq!(s.plant_stall_end(10), Some(32));
        assert_eq!(s.plant_stall_end(31), Some(32));
        assert_eq!(s.plant_stall_end(32), None);
    }

    #[test]
    fn apply_next_applies_the_newest_command_arrived_by_each_deadline() {
        let ms = Duration::from_millis(1);
        let deadline = 0.5e-3;
        // No delay: every command applies at its own tick.
        let s = InjectSpec::parse("").unwrap().schedule(ms);
        let mut q = LateQueue::new(1, &s);
        let mut v = [0.0];
        for k in 0..5 {
            q.push(k, &[k as f64]);
            assert_eq!(q.pick(&s, k, deadline, &mut v), Some(k));
            assert_eq!(v[0], k as f64);
        }
        // 2.2 ms in all: c_i arrives at t_i + 2.2 ms, by tick i + 2's deadline (2.5 ms), not
        // by i + 1's (1.5 ms): the plant applies c_{k-2} at tick k, and holds at ticks 0 and 1.
        let s = InjectSpec::parse("delay-y=1200us,delay-v=1ms")
            .unwrap()
            .schedule(ms);
        let mut q = LateQueue::new(1, &s);
        assert_eq!(q.horizon(), 4);
        let picked: Vec<Option<u64>> = (0..6)
            .map(|k| {
                q.push(k, &[k as f64]);
                q.pick(&s, k, deadline, &mut v)
            })
            .collect();
        assert_eq!(picked, [None, None, Some(0), Some(1), Some(2), Some(3)]);
        // A command not delivered (never pushed) is skipped; nothing older than the last
        // applied one applies again.
        let mut q = LateQueue::new(1, &s);
        for k in 0..4 {
            if k != 1 {
                q.push(k, &[k as f64]);
            }
            q.pick(&s, k, deadline, &mut v);
        }
        assert_eq!(q.pick(&s, 4, deadline, &mut v), Some(2));
        assert_eq!(q.pick(&s, 4, deadline, &mut v), None);
    }

    #[test]
    fn the_release_queue_applies_the_newest_released_command_by_each_deadline() {
        let ms = Duration::from_millis(1);
        let s = InjectSpec::parse("delay-v=2200us").unwrap().schedule(ms);
        let mut q = ReleaseQueue::new(1, &s).unwrap();
        // LateQueue's H (4) plus one tick of real latency.
        assert_eq!(q.horizon(), 5);
        let mut v = [0.0];
        // c_k received 100 µs after t_k = k ms, released 2.2 ms later; deadlines at k ms + 0.5.
        let picked: Vec<Option<u64>> = (0..6u64)
            .map(|k| {
                q.push(
                    k,
                    k * 1_000_000 + 2_300_000,
                    k * 1_000_000 + 100_000,
                    &[k as f64],
                );
                q.pick(k, k * 1_000_000 + 500_000, false, &mut v)
                    .map(|p| p.0)
            })
            .collect();
        assert_eq!(picked, [None, None, Some(0), Some(1), Some(2), Some(3)]);
        assert_eq!(v[0], 3.0);
        // The discard rule: only the tick's own answer, and only if released in time.
        let mut q = ReleaseQueue::new(1, &s).unwrap();
        q.push(3, 3_400_000, 3_100_000, &[3.0]);
        assert_eq!(
            q.pick(3, 3_500_000, true, &mut v),
            Some((3, 3_400_000, 3_100_000))
        );
        q.push(4, 4_600_000, 4_100_000, &[4.0]);
        assert_eq!(q.pick(4, 4_500_000, true, &mut v), None);
        assert_eq!(q.pick(5, 5_500_000, true, &mut v), None);
        // Too long a delay for the line is refused.
        let long = InjectSpec::parse("delay-y=2s").unwrap().schedule(ms);
        assert!(ReleaseQueue::new(1, &long).is_none());
    }

    #[test]
    fn draws_are_a_function_of_seed_item_and_tick() {
        let a = InjectSpec::parse("drop-y=0.1,drop-v=0.1,seed=5")
            .unwrap()
            .schedule(Duration::from_millis(1));
        let b = a.clone();
        let n = 100_000u64;
        let dy: Vec<bool> = (0..n).map(|k| a.drop_y(k)).collect();
        // Asked in reverse order by another copy: the same draws.
        assert!((0..n).rev().all(|k| b.drop_y(k) == dy[k as usize]));
        let rate = dy.iter().filter(|&&d| d).count() as f64 / n as f64;
        assert!((0.095..0.105).contains(&rate), "{rate}");
        // The streams are independent, and another seed draws others.
        let both = (0..n).filter(|&k| a.drop_y(k) && a.drop_v(k)).count() as f64 / n as f64;
        assert!((0.008..0.012).contains(&both), "{both}");
        let c = InjectSpec::parse("drop-y=0.1,seed=6")
            .unwrap()
            .schedule(Duration::from_millis(1));
        assert!((0..n).any(|k| c.drop_y(k) != dy[k as usize]));
    }
}
