//! What every ringleader process shares: wire types, the scenario model, the paper's control
//! laws as pure functions, service naming and the iceoryx2 set-up.

pub mod control;
pub mod domain;
pub mod doorbell;
pub mod id;
pub mod ipc;
pub mod latency;
pub mod launch;
pub mod messages;
pub mod mission;
pub mod placement;
pub mod process;
pub mod report;
pub mod run_folder;
pub mod scenario;
pub mod services;
pub mod trajectory;
pub mod wake;
