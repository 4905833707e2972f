//! fuzzloop's integration tests, one binary (as ripgrep's `tests/tests.rs`): closed loops
//! in-process, and over real iceoryx2 shared memory (and UDP / Unix sockets) between real
//! processes of this build. The helpers are the `fuzzloop_tests` library (`tests/src`), the one
//! helpers module. Modules are named by what they test: `controller_*` the controller daemon and
//! law in a loop, `plant_*` the plant's loop, `transport_*` the transport seam, `sim_*` the
//! simulator and its CLI, `faults_*` / `hostile_*` / `handshake_*` failures, `external_*` a plant
//! of another language, `run_loop` / `socket_loop` the two-process loop.
//!
//! Run one module with `cargo test -p fuzzloop-tests --test suite <module>::`.

// The allocation tests (`*alloc*`) count per thread, so every other test running beside them in
// this binary leaves their counts alone.
#[global_allocator]
static GLOBAL: fuzzloop_rt::alloc_count::CountingAllocator =
    fuzzloop_rt::alloc_count::CountingAllocator;

mod bad_configs;
mod bench_smoke;
mod controller_ad;
mod controller_alloc;
mod controller_chain_m4;
mod controller_closed_loop;
mod controller_daemons;
mod controller_no_alloc;
mod controller_warm_up;
mod external_mode;
mod external_python;
mod faults_inject;
mod faults_isolation;
mod faults_permissions;
mod faults_run;
mod faults_watchdog;
mod habits;
mod handshake_refusals;
mod hdr_java;
mod hostile_peers;
mod hostile_props;
mod plant_late_answers;
mod plant_no_alloc;
mod real_delays;
mod run_loop;
mod sim_alloc;
mod sim_cli;
mod sim_config;
mod sim_examples;
mod sim_expr;
mod sim_golden;
mod socket_loop;
mod transport_iceoryx2_no_alloc;
mod transport_iceoryx2_round_trip;
mod transport_socket_round_trip;
mod transport_zenoh;
mod zenoh_netns;
