//! The controller's per-sample path allocates nothing: its loop runs against an in-memory plant
//! (a test double of the transport seam that publishes the next sample as soon as the previous
//! one is answered) under a counting global allocator, armed only on the loop's thread while the
//! loop runs. The loop over real iceoryx2 is tested in `daemons.rs`.

use fuzzloop_rt::alloc_count::{CountingAllocator, thread_allocations};
use std::time::Duration;

use fuzzloop_controller::node::cli::ControllerConfigFile;
use fuzzloop_controller::node::tick::{ControllerLoop, LoopEnd, LoopSetup};
use fuzzloop_protocol::handshake::{self, Expected};
use fuzzloop_protocol::plant_to_controller::{
    DESCRIPTOR_FLAG_LOCKSTEP, OUTPUT_FLAG_LAST, OUTPUT_FLAG_LOCKSTEP,
};
use fuzzloop_protocol::{Command, ControllerHello, PROTOCOL_VERSION, PlantDescriptor, PlantOutput};
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_rt::status::StatusBoard;
use fuzzloop_transport::{ControllerTransport, TransportError};

#[global_allocator]
static GLOBAL: CountingAllocator = CountingAllocator;

const RUN: u64 = 7;
const T_NS: u64 = 1_000_000;

/// A lockstep plant in memory: sample k+1 is there once command k was published.
struct Plant {
    next: u64,
    ticks: u64,
    ready: bool,
    answered: u64,
}

impl ControllerTransport for Plant {
    fn name(&self) -> &'static str {
        "memory"
    }
    fn receive_descriptor(&mut self) -> Result<Option<PlantDescriptor>, TransportError> {
        Ok(None)
    }
    fn publish_hello(&mut self, _: &ControllerHello) -> Result<(), TransportError> {
        Ok(())
    }
    fn peer_present(&mut self) -> Result<bool, TransportError> {
        Ok(true)
    }
    fn receive_output(&mut self) -> Result<Option<PlantOutput>, TransportError> {
        if !self.ready || self.next >= self.ticks {
            return Ok(None);
        }
        self.ready = false;
        let k = self.next;
        self.next += 1;
        let mut y = PlantOutput {
            run_id: RUN,
            seq: k,
            t_plant_s: k as f64 * 1e-3,
            t_pub_ns: fuzzloop_rt::clock::monotonic_ns(),
            deadline_ns: 1_000_000_000 + k * T_NS,
            n_outputs: 2,
            flags: OUTPUT_FLAG_LOCKSTEP
                | if k + 1 == self.ticks {
                    OUTPUT_FLAG_LAST
                } else {
                    0
                },
            ..Default::default()
        };
        y.y[0] = (k as f64 * 1e-3).sin() * 0.5;
        y.y[1] = 0.1;
        Ok(Some(y))
    }
    fn block_for_output(&mut self, _: Duration) -> Result<(), TransportError> {
        Ok(())
    }
    fn publish_command(&mut self, c: &Command) -> Result<(), TransportError> {
        assert_eq!((c.run_id, c.seq), (RUN, self.answered));
        assert!(c.check().is_ok());
        self.answered += 1;
        self.ready = true;
        Ok(())
    }
}

#[test]
fn the_controller_loop_allocates_nothing_per_sample() {
    let (_, text) = fuzzloop_rt::builtin::example(1).unwrap();
    let file = ControllerConfigFile::from_toml(text).unwrap();
    let params =
        fuzzloop_controller::config::build_params(&file.controller, &file.reference).unwrap();
    let controller = fuzzloop_law::Controller::new(&params, 1e-3).unwrap();
    let names = (0..controller.state().len())
        .map(|k| params.state_name(k))
        .collect();
    let ticks = 2_500;
    let mut lp = ControllerLoop::new(
        controller,
        names,
        1e6,
        ticks,
        1e-3,
        StatusBoard::new(&["a", "b"]),
    )
    .unwrap();
    let d = PlantDescriptor {
        protocol_version: PROTOCOL_VERSION,
        flags: DESCRIPTOR_FLAG_LOCKSTEP,
        run_id: RUN,
        period_ns: T_NS,
        n_outputs: 2,
        n_inputs: 2,
        ..Default::default()
    };
    let expected = Expected::new(2, 2, T_NS);
    let setup = LoopSetup {
        descriptor: d,
        hello: handshake::hello(&d, &expected, 1, &Ok(())),
        lockstep: true,
        wait: WaitStrategy::Predict,
        spin_window_ns: 50_000,
        plant_timeout_ns: 10_000_000_000,
    };
    let mut plant = Plant {
        next: 0,
        ticks,
        ready: true,
        answered: 0,
    };
    let stop = Shutdown::manual();
    let before = thread_allocations();
    let end = lp.run(&mut plant, &setup, &stop).unwrap();
    let allocations = thread_allocations() - before;
    assert_eq!(end, LoopEnd::Finished);
    assert_eq!(allocations, 0, "the controller loop allocated");
    assert_eq!((plant.answered, lp.rows.len() as u64), (ticks, ticks));
    assert_eq!(lp.rejected.total(), 0);
}
