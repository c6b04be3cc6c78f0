//! Zenoh's thread pools, folded into one thread for an agent.
//!
//! By default Zenoh keeps five tokio runtimes (app, acc, tx, rx, net) with their own threads.
//! A TCP link is registered with the I/O driver of the runtime that opened it (net or acc)
//! while its reading task runs on rx, whose two workers also wake each other: a received
//! bundle woke three threads of the receiving agent (measured per thread in a lockstep run of
//! the three-host preset, docs/hosts.md#speed). With every pool handed over to one runtime of
//! one worker, the thread that is woken by the socket reads it and delivers the bundle.

/// The value of Zenoh's `ZENOH_RUNTIME` that puts every pool on `app`, with one worker.
pub const ONE_THREAD: &str = "(app: (worker_threads: 1), acc: (handover: app), \
     tx: (handover: app), rx: (handover: app), net: (handover: app))";

/// Sets `ZENOH_RUNTIME` to [`ONE_THREAD`] unless the user has set it. Zenoh reads the variable
/// when it first starts a runtime, so this is called first thing in `main`, while the process
/// has one thread (the environment is not guarded against other threads reading it).
pub fn fold_into_one_thread() {
    if std::env::var_os(ENV).is_none() {
        std::env::set_var(ENV, ONE_THREAD);
    }
}

/// Zenoh's variable (`zenoh_runtime::ZENOH_RUNTIME_ENV`, which `zenoh` does not re-export).
pub const ENV: &str = "ZENOH_RUNTIME";

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_setting_names_every_pool_of_zenoh() {
        for pool in ["app:", "acc:", "tx:", "rx:", "net:"] {
            assert!(
                ONE_THREAD.contains(pool),
                "{pool} missing from {ONE_THREAD}"
            );
        }
        assert_eq!(ONE_THREAD.matches("handover: app").count(), 4);
    }
}
