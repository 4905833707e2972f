//! Late answers are counted and timed, never applied: the plant's real-time loop against an
//! in-memory controller that withholds every 10th answer until the next tick. Each withheld tick
//! holds its previous command (`late_commands`), its answer arrives a tick later and is discarded
//! (`stale_commands`), and `control_delay` times it all the same, so that the delay's tail shows
//! the late ticks and not only the timely ones.
//!
//! The transport is a test double of the seam (`fuzzloop_tests::plant_loop::MemController`), not an IPC test.

use fuzzloop_node::LoopEnd;
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_tests::plant_loop::{MemController, plant_loop};

/// The command a withheld (late) answer carries: if it were ever applied, the plant's trace
/// would show it.
const LATE_V: f64 = 7.0;

#[test]
fn late_answers_are_held_counted_and_timed_but_never_applied() {
    let stop = Shutdown::manual();
    let period_ns = 1_000_000;
    let (mut role, mut lp) = plant_loop(400, WaitStrategy::Spin);
    let mut t = MemController::answering([0.0, 0.0]).withholding(|seq| seq % 10 == 5, [LATE_V; 2]);
    let first = fuzzloop_rt::clock::monotonic_ns() + 2_000_000;
    let end = role.run_realtime(&mut t, &mut lp, first, &stop).unwrap();
    assert_eq!(end, LoopEnd::Finished);

    // A tick the ticker skipped (this machine stalled the test) publishes nothing and so is
    // neither withheld nor answered; every published seq ending in 5 was withheld.
    let withheld = t.n_withheld;
    assert!(withheld >= 30, "withheld {withheld}");
    assert_eq!(lp.late_commands, withheld, "each withheld tick held");
    // The last withheld answer may still be queued when the run ends (a seq ending in 5 as the
    // last tick is impossible with 400 ticks, but a skipped successor can leave it pending).
    let delivered = withheld - u64::from(t.withheld.is_some());
    assert_eq!(role.stale_commands, delivered, "each late answer discarded");
    let cd = lp.latency.percentiles()["control_delay"];
    let timely = 400 - lp.overruns - withheld;
    assert_eq!(
        cd.count,
        timely + delivered,
        "timely and late answers timed"
    );
    // A late answer is taken from the transport at a later tick's wait, after that tick's
    // deadline: its delay is at least one period by construction of the ticker's grid.
    assert!(
        cd.max >= period_ns,
        "the late answers are in the tail: {cd:?}"
    );

    // Never applied: the timely answers carry v = 0, so every row's v is 0 (columns from the
    // end: v1, v2, u1, u2, late, skipped), the rows flagged late are the held ticks and those
    // flagged skipped the overrun grid points (docs/files.md).
    let mut csv = Vec::new();
    lp.rows.write_csv(&mut csv).unwrap();
    let text = String::from_utf8(csv).unwrap();
    let header: Vec<&str> = text.lines().next().unwrap().split(',').collect();
    assert_eq!(header[header.len() - 2..], ["late", "skipped"]);
    let (mut late_rows, mut skipped_rows) = (0, 0);
    for line in text.lines().skip(1) {
        let c: Vec<&str> = line.split(',').collect();
        let m = c.len();
        let v: [f64; 2] = [c[m - 6].parse().unwrap(), c[m - 5].parse().unwrap()];
        assert_eq!(v, [0.0, 0.0], "a late answer was applied: {line}");
        late_rows += u64::from(c[m - 2] == "1");
        skipped_rows += u64::from(c[m - 1] == "1");
    }
    assert_eq!(late_rows, withheld, "late: the withheld answers");
    assert_eq!(
        skipped_rows, lp.overruns,
        "skipped: the overrun grid points"
    );
}
