//! An agent's Zenoh runs on one thread: the setting is one Zenoh accepts, and after it a
//! session with a live link has no threads of the other pools. A process of its own (this test
//! file), since Zenoh reads the variable once per process.

mod support;

use bridge::runtime;
use std::time::{Duration, Instant};
use zenoh::Wait;

fn thread_names() -> Vec<String> {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return Vec::new();
    };
    tasks
        .filter_map(|t| std::fs::read_to_string(t.ok()?.path().join("comm")).ok())
        .map(|n| n.trim().to_string())
        .collect()
}

#[test]
fn zenoh_takes_the_one_thread_setting_and_starts_no_other_pool() {
    std::env::remove_var(runtime::ENV);
    runtime::fold_into_one_thread();
    assert_eq!(
        std::env::var(runtime::ENV).ok().as_deref(),
        Some(runtime::ONE_THREAD)
    );
    let (a, b) = support::sessions();
    let sub = b.declare_subscriber("t/one").wait().expect("subscriber");
    // A message that arrives has crossed a link read by a task of the folded runtime.
    let until = Instant::now() + Duration::from_secs(10);
    let got = loop {
        a.put("t/one", "x").wait().expect("put");
        if let Ok(Some(s)) = sub.recv_timeout(Duration::from_millis(50)) {
            break Some(s);
        }
        if Instant::now() > until {
            break None;
        }
    };
    assert!(got.is_some(), "nothing crossed the link");
    let names = thread_names();
    for pool in ["rx-", "tx-", "net-", "acc-"] {
        assert!(
            !names.iter().any(|n| n.starts_with(pool)),
            "a thread of pool {pool} runs: {names:?}"
        );
    }
    assert!(names.iter().any(|n| n.starts_with("app-")), "{names:?}");
}
