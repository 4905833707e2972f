//! What the plant's in-process loop tests share: the Example 1 plant loop, and a controller in
//! memory behind the transport seam (a test double, not an IPC test: the loops over real
//! iceoryx2 are tested in `tests/tests/suite/controller_daemons.rs` and the other suite modules).

use std::collections::VecDeque;
use std::time::Duration;

use fuzzloop_node::plant_end::{PLANT_PHASES, PlantRole, SafeTrip};
use fuzzloop_node::{DaemonArgs, LoopCore, Plan};
use fuzzloop_plant::config::PlantSection;
use fuzzloop_plant::model::Simulated;
use fuzzloop_protocol::{Command, ControllerHello, PlantDescriptor, PlantOutput, Telemetry};
use fuzzloop_rt::config::WaitStrategy;
use fuzzloop_rt::status::StatusBoard;
use fuzzloop_transport::{PlantTransport, TransportError};

/// The plant role of Example 1 for `ticks` ticks at 1 kHz waiting with `wait` (watchdog not
/// armed), and its loop core.
pub fn plant_loop(ticks: u64, wait: WaitStrategy) -> (PlantRole<Simulated>, LoopCore<SafeTrip>) {
    let args = DaemonArgs {
        period: Some(Duration::from_millis(1)),
        duration: Some(Duration::from_millis(ticks)),
        ..Default::default()
    };
    let (mut plan, file) =
        Plan::load::<toml::Value, toml::Value, PlantSection>(&args, false, Some(wait)).unwrap();
    plan.bound = 1e6;
    plan.loop_cfg.spin_window = Duration::from_micros(50);
    plan.loop_cfg.command_deadline = 0.5;
    let plant = fuzzloop_plant::config::build_plant(&file.plant).unwrap();
    let role = PlantRole::new(plan, Simulated(plant)).unwrap();
    let core = fuzzloop_node::node::new_core(&role, StatusBoard::new(&PLANT_PHASES)).unwrap();
    (role, core)
}

/// A controller in memory: answers each published sample at once with `v`, except the samples
/// `withhold` picks, whose answer (carrying `late_v`) it delivers with the next sample's,
/// before it. Its queue is allocated up front: answering allocates nothing.
pub struct MemController {
    /// The command of a timely answer.
    pub v: [f64; 2],
    /// The command of a withheld (late) answer.
    pub late_v: [f64; 2],
    /// Which samples (by seq) to answer late.
    pub withhold: fn(u64) -> bool,
    /// Samples published.
    pub outputs: u64,
    /// The sequence number of the last output published.
    pub last_seq: Option<u64>,
    /// Telemetry samples published.
    pub telemetry: u64,
    /// Samples whose answer was withheld.
    pub n_withheld: u64,
    /// A withheld answer not yet delivered.
    pub withheld: Option<Command>,
    queue: VecDeque<Command>,
}

impl MemController {
    /// Answers every sample at once with `v`.
    pub fn answering(v: [f64; 2]) -> Self {
        MemController {
            v,
            late_v: v,
            withhold: |_| false,
            outputs: 0,
            last_seq: None,
            telemetry: 0,
            n_withheld: 0,
            withheld: None,
            queue: VecDeque::with_capacity(4),
        }
    }

    /// Answers the samples `withhold` picks a tick late, with `late_v`.
    pub fn withholding(mut self, withhold: fn(u64) -> bool, late_v: [f64; 2]) -> Self {
        self.withhold = withhold;
        self.late_v = late_v;
        self
    }
}

impl PlantTransport for MemController {
    fn name(&self) -> &'static str {
        "memory"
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
        self.last_seq = Some(y.seq);
        let mut c = Command {
            run_id: y.run_id,
            seq: y.seq,
            t_pub_ns: y.t_pub_ns,
            n_inputs: y.n_outputs,
            ..Default::default()
        };
        if let Some(late) = self.withheld.take() {
            self.queue.push_back(late);
        }
        if (self.withhold)(y.seq) {
            c.v[..2].copy_from_slice(&self.late_v);
            self.withheld = Some(c);
            self.n_withheld += 1;
        } else {
            c.v[..2].copy_from_slice(&self.v);
            self.queue.push_back(c);
        }
        Ok(())
    }
    fn receive_command(&mut self) -> Result<Option<Command>, TransportError> {
        Ok(self.queue.pop_front())
    }
    fn block_for_command(&mut self, _: Duration) -> Result<(), TransportError> {
        Ok(())
    }
    fn publish_telemetry(&mut self, _: &Telemetry) -> Result<(), TransportError> {
        self.telemetry += 1;
        Ok(())
    }
}
