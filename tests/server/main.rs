//! Integration tests that run a real assist server (in process or as the `iart` binary): the wire
//! protocol, shutdown and crash recovery, the harness and the demo end to end, model refusal, TLS, two nodes behind HAProxy, and the
//! realtime experiment and its report. One test binary, so that these link the inference stack once.

#[path = "../dagger_util/mod.rs"]
mod dagger_util;
#[path = "../server_util/mod.rs"]
mod server_util;

mod demo_e2e;
mod experiment_realtime;
mod harness_e2e;
mod model_refusal;
mod report_realtime;
mod server_protocol;
mod server_shutdown;
mod server_tls;
mod two_nodes;
