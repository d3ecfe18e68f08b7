//! Prints the robot state whenever a joint moves faster than a threshold (debugging aid):
//! `cargo run -p unstuck-e2e --example watch -- NAMESPACE [THRESHOLD]`.
use std::time::Duration;
use unstuck_msgs::{CommandMsg, StateMsg};
use unstuck_runtime::Ipc;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let ns = args.get(1).cloned().unwrap_or_else(|| "unstuck".into());
    let thr: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(2.0);
    let ipc = Ipc::new("watch", &ns).expect("node");
    let states = ipc.subscriber::<StateMsg>().expect("sub");
    let cmds = ipc.subscriber::<CommandMsg>().expect("sub");
    let mut last_cmd: Option<CommandMsg> = None;
    let mut printed = 0;
    loop {
        if !states.wait(Duration::from_secs(5)).expect("wait") {
            break;
        }
        while let Some(c) = cmds.receive().expect("recv") {
            last_cmd = Some(c);
        }
        while let Some(s) = states.receive().expect("recv") {
            if s.dq.iter().any(|v| v.abs() > thr) && printed < 40 {
                printed += 1;
                let f = |v: &[f64; 7]| {
                    v.iter()
                        .map(|x| format!("{x:7.3}"))
                        .collect::<Vec<_>>()
                        .join(" ")
                };
                println!("t={:.3} mode={} dq=[{}]", s.time, s.robot_mode, f(&s.dq));
                println!(
                    "        tau_d=[{}] ext=[{}]",
                    f(&s.tau_d),
                    f(&s.tau_ext_hat)
                );
                if let Some(c) = last_cmd {
                    println!(
                        "        cmd tick {} kind {} mode {} values=[{}]",
                        c.tick,
                        c.kind,
                        c.mode,
                        f(&c.values)
                    );
                }
            }
        }
    }
}
