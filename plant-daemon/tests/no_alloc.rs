//! The plant's per-tick path allocates nothing: the real-time and the lockstep loop run against an
//! in-memory transport (a controller that answers every sample at once) under a counting global
//! allocator, armed only on the loop's thread and only while the loop runs.
//!
//! The transport here is a test double of the seam, not an IPC test: the loops over real
//! iceoryx2 are tested in `controller-daemon/tests/daemons.rs`.

use fuzzloop_rt::alloc_count::{CountingAllocator, thread_allocations};
use std::time::Duration;

use fuzzloop_plant::node::tick::{LoopEnd, LoopTiming, PlantLoop};
use fuzzloop_plant::plant::PlantSim;
use fuzzloop_protocol::{Command, ControllerHello, PlantDescriptor, PlantOutput, Telemetry};
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_rt::status::StatusBoard;
use fuzzloop_transport::{PlantTransport, TransportError};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

/// A controller in memory: answers the last published sample with v = (0.5, -0.5).
#[derive(Default)]
struct Echo {
    pending: Option<Command>,
    outputs: u64,
    telemetry: u64,
}

impl PlantTransport for Echo {
    fn name(&self) -> &'static str {
        "echo"
    }
    fn publish_descriptor(&mut self, _: &PlantDescriptor) -> Result<(), TransportError> {
        Ok(())
    }
    fn refresh(&mut self) -> Result<(), TransportError> {
        Ok(())
    }
    fn receive_hello(&mut self) -> Result<Option<ControllerHello>, TransportError> {
        Ok(None)
    }
    fn controller_connected(&mut self) -> Result<bool, TransportError> {
        Ok(true)
    }
    fn peer_present(&mut self) -> Result<bool, TransportError> {
        Ok(true)
    }
    fn publish_output(&mut self, y: &PlantOutput) -> Result<(), TransportError> {
        self.outputs += 1;
        let mut c = Command {
            run_id: y.run_id,
            seq: y.seq,
            t_pub_ns: y.t_pub_ns,
            n_inputs: y.n_outputs,
            ..Default::default()
        };
        c.v[0] = 0.5;
        c.v[1] = -0.5;
        self.pending = Some(c);
        Ok(())
    }
    fn receive_command(&mut self) -> Result<Option<Command>, TransportError> {
        Ok(self.pending.take())
    }
    fn block_for_command(&mut self, _: Duration) -> Result<(), TransportError> {
        Ok(())
    }
    fn publish_telemetry(&mut self, _: &Telemetry) -> Result<(), TransportError> {
        self.telemetry += 1;
        Ok(())
    }
}

fn plant_loop(ticks: u64) -> PlantLoop {
    let (_, text) = fuzzloop_rt::builtin::example(1).unwrap();
    let file: fuzzloop_plant::node::cli::PlantConfigFile =
        fuzzloop_rt::config::ConfigFile::from_toml(text).unwrap();
    let plant = PlantSim::from_section(&file.plant).unwrap();
    PlantLoop::new(
        plant,
        42,
        ticks,
        1e-3,
        1e6,
        StatusBoard::new(&["a", "b", "c"]),
    )
    .unwrap()
}

fn armed<T>(f: impl FnOnce() -> T) -> (T, u64) {
    let before = thread_allocations();
    let r = f();
    (r, thread_allocations() - before)
}

#[test]
fn the_plant_loops_allocate_nothing_per_tick() {
    let stop = Shutdown::manual();

    // Lockstep: 1500 ticks (one status update; the open loop with this constant command
    // leaves the plant's bound after 1.6 s).
    let mut lp = plant_loop(1_500);
    let mut t = Echo::default();
    let (end, allocations) = armed(|| lp.run_lockstep(&mut t, 1_000_000, &stop).unwrap());
    assert_eq!(end, LoopEnd::Finished);
    assert_eq!(allocations, 0, "lockstep allocated");
    assert_eq!(
        (lp.rows.len(), t.outputs, t.telemetry),
        (1_500, 1_500, 1_500)
    );
    assert_eq!(lp.late_commands, 0);

    // Real time at 1 kHz for 1.2 s, every wait strategy.
    for wait in [
        WaitStrategy::Spin,
        WaitStrategy::Predict,
        WaitStrategy::Blocking,
    ] {
        let mut lp = plant_loop(1_200);
        let mut t = Echo::default();
        let timing = LoopTiming {
            period_ns: 1_000_000,
            command_budget_ns: 500_000,
            spin_window_ns: 50_000,
            wait,
        };
        let first = fuzzloop_rt::clock::monotonic_ns() + 2_000_000;
        let (end, allocations) = armed(|| lp.run_realtime(&mut t, &timing, first, &stop).unwrap());
        assert_eq!(end, LoopEnd::Finished, "{wait}");
        assert_eq!(allocations, 0, "{wait}: the real-time loop allocated");
        assert_eq!(lp.rows.len(), 1_200, "{wait}");
        // Every tick that was not skipped published a sample and had its answer.
        assert_eq!(t.outputs, 1_200 - lp.overruns, "{wait}");
        assert_eq!(lp.late_commands, 0, "{wait}");
    }
}
