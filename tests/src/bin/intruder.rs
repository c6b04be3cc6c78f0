//! A foreign process that tries to command a robot of a running fleet: it opens the robot's
//! command service with the run's iceoryx2 config and tries to publish on it. Used by the
//! safe-command-path tests. Exit status 3 when iceoryx2 refuses it a publisher, 0 when it could
//! publish (it then sends a plausible command, a non-finite one and one naming another robot).

use common::ipc::{self, Limits};
use common::messages::Command;
use common::process::RunContext;
use std::path::PathBuf;

fn main() {
    let mut args = std::env::args().skip(1);
    let (Some(run), Some(robot)) = (
        args.next(),
        args.next().and_then(|r| r.parse::<usize>().ok()),
    ) else {
        eprintln!("usage: intruder RUN_DIR ROBOT_ID");
        std::process::exit(2);
    };
    let rc = match RunContext::open(&PathBuf::from(&run)) {
        Ok(rc) => rc,
        Err(e) => {
            eprintln!("intruder: {e}");
            std::process::exit(2);
        }
    };
    let lim = Limits::new(rc.scenario.robot_count());
    let node = ipc::create_node(&rc.config, "intruder").unwrap_or_else(|e| {
        eprintln!("intruder: {e}");
        std::process::exit(2)
    });
    match common::services::cmd(robot).publisher(&node, &lim) {
        Err(e) => {
            println!("refused: {}", common::process::chain(&e));
            std::process::exit(3);
        }
        Ok(p) => {
            let seq = u64::MAX / 2;
            let forged = [
                Command {
                    robot: robot as u32,
                    seq,
                    frame: seq,
                    u: [900.0, 0.0],
                    valid: 1,
                    ..Default::default()
                },
                Command {
                    robot: robot as u32,
                    seq: seq + 1,
                    frame: seq + 1,
                    u: [f64::NAN, 0.0],
                    valid: 1,
                    ..Default::default()
                },
                Command {
                    robot: robot as u32 + 1,
                    seq: seq + 2,
                    frame: seq + 2,
                    u: [1.0, 0.0],
                    valid: 1,
                    ..Default::default()
                },
            ];
            for c in forged {
                if let Err(e) = p.send_copy(c) {
                    eprintln!("intruder: send: {e:?}");
                }
            }
            println!("published {} forged commands on robot/{robot}/cmd", 3);
            // Stay long enough for the plant to read them: samples of a publisher that is gone
            // are gone too.
            std::thread::sleep(std::time::Duration::from_secs(1));
        }
    }
}
