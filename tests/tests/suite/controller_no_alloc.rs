//! The controller's per-sample path allocates nothing: its loop runs against an in-memory plant
//! (a test double of the transport seam that publishes the next sample as soon as the previous
//! one is answered) under a counting global allocator, armed only on the loop's thread while the
//! loop runs. The loop over real iceoryx2 is tested in `daemons.rs`.

use fuzzloop_rt::alloc_count::thread_allocations;
use std::time::Duration;

use fuzzloop_controller::cli::{ControllerArgs, role};
use fuzzloop_node::controller_end::CONTROLLER_PHASES;
use fuzzloop_node::{DaemonArgs, LoopEnd};
use fuzzloop_protocol::handshake::{self, Expected};
use fuzzloop_protocol::plant_to_controller::{
    DESCRIPTOR_FLAG_LOCKSTEP, OUTPUT_FLAG_LAST, OUTPUT_FLAG_LOCKSTEP,
};
use fuzzloop_protocol::{Command, ControllerHello, PROTOCOL_VERSION, PlantDescriptor, PlantOutput};
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::shutdown::Shutdown;
use fuzzloop_rt::status::StatusBoard;
use fuzzloop_transport::{ControllerTransport, TransportError};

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
            n_inputs: 2,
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
    let ticks = 2_500;
    let args = ControllerArgs {
        common: DaemonArgs {
            duration: Some(Duration::from_millis(ticks)),
            ..Default::default()
        },
        wait: Some(WaitStrategy::Predict),
        ..Default::default()
    };
    let mut r = role(&args).unwrap();
    let mut lp = fuzzloop_node::node::new_core(&r, StatusBoard::new(&CONTROLLER_PHASES)).unwrap();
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
    let hello = handshake::hello(&d, &expected, 1, &Ok(()));
    let mut plant = Plant {
        next: 0,
        ticks,
        ready: true,
        answered: 0,
    };
    let stop = Shutdown::manual();
    let before = thread_allocations();
    let end = r.run_loop(&mut plant, &mut lp, d, hello, &stop).unwrap();
    let allocations = thread_allocations() - before;
    assert_eq!(end, LoopEnd::Finished);
    assert_eq!(allocations, 0, "the controller loop allocated");
    assert_eq!((plant.answered, lp.rows.len() as u64), (ticks, ticks));
    assert_eq!(lp.rejected.total(), 0);
}
