//! The shared-memory layer end to end inside one process: typed topics with wake-ups, history
//! for late joiners, namespaces that isolate stacks, and the goal request/response.

use std::time::{Duration, Instant};

use unstuck_msgs::{GoalStatus, StateMsg};
use unstuck_runtime::Ipc;
use unstuck_testkit::{build, namespace};

#[test]
fn publish_wake_and_drain() {
    let ns = namespace("a");
    let a = Ipc::new("pub", &ns).expect("node");
    let b = Ipc::new("sub", &ns).expect("node");
    let p = a.publisher::<StateMsg>().expect("publisher");
    let s = b.subscriber::<StateMsg>().expect("subscriber");
    assert!(
        !s.wait(Duration::from_millis(20)).expect("wait"),
        "nothing sent yet"
    );
    for k in 0..5 {
        p.send(&StateMsg::zeroed(k)).expect("send");
    }
    assert!(s.wait(Duration::from_secs(1)).expect("wait"));
    let mut ticks = Vec::new();
    while let Some(m) = s.receive().expect("receive") {
        ticks.push(m.tick);
    }
    assert_eq!(ticks, vec![0, 1, 2, 3, 4]);
    // The coalesced notifications are consumed: the next wait times out.
    let t = Instant::now();
    assert!(!s.wait(Duration::from_millis(30)).expect("wait"));
    assert!(t.elapsed() >= Duration::from_millis(25));
}

#[test]
fn late_subscriber_gets_the_latest_state() {
    let ns = namespace("b");
    let a = Ipc::new("pub", &ns).expect("node");
    let p = a.publisher::<StateMsg>().expect("publisher");
    p.send(&StateMsg::zeroed(1)).expect("send");
    p.send(&StateMsg::zeroed(2)).expect("send");
    let b = Ipc::new("late", &ns).expect("node");
    let s = b.subscriber::<StateMsg>().expect("subscriber");
    // The history is delivered when the publisher next updates its connections (on send).
    p.send(&StateMsg::zeroed(3)).expect("send");
    let mut last = None;
    while let Some(m) = s.receive().expect("receive") {
        last = Some(m.tick);
    }
    assert_eq!(last, Some(3));
}

#[test]
fn namespaces_are_isolated() {
    let a = Ipc::new("pub", &namespace("c1")).expect("node");
    let b = Ipc::new("sub", &namespace("c2")).expect("node");
    let p = a.publisher::<StateMsg>().expect("publisher");
    let s = b.subscriber::<StateMsg>().expect("subscriber");
    p.send(&StateMsg::zeroed(7)).expect("send");
    assert!(!s.wait(Duration::from_millis(20)).expect("wait"));
    assert!(s.receive().expect("receive").is_none());
}

#[test]
fn goal_request_response() {
    let ns = namespace("d");
    let planner = Ipc::new("planner", &ns).expect("node");
    let server = planner.goal_server().expect("server");
    // Ports are !Send: the client lives on its own thread with its own node.
    let ns2 = ns.clone();
    let handle = std::thread::spawn(move || {
        let cli = Ipc::new("cli", &ns2).expect("node");
        let client = cli.goal_client().expect("client");
        let req = build::goal_request(42).q_f([0.0; 7]).t_f(3.0).build();
        client
            .request(&req, Duration::from_secs(5))
            .expect("request")
    });
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut served = 0;
    while served == 0 && Instant::now() < deadline {
        served = server
            .serve(|r| {
                build::goal_response(r.id)
                    .rejected("t_f = 3 s is not after now")
                    .build()
            })
            .expect("serve");
        std::thread::sleep(Duration::from_millis(1));
    }
    let resp = handle.join().expect("client thread").expect("answered");
    assert_eq!(resp.id, 42);
    assert_eq!(resp.goal_status().expect("status"), GoalStatus::Rejected);
    assert_eq!(resp.reason.as_str(), "t_f = 3 s is not after now");
}

#[test]
fn a_publisher_that_starts_after_its_subscriber_reaches_it() {
    let ns = namespace("e");
    let b = Ipc::new("sub", &ns).expect("node");
    let s = b
        .subscriber::<unstuck_msgs::FrictionStatsMsg>()
        .expect("subscriber");
    let a = Ipc::new("pub", &ns).expect("node");
    let p = a
        .publisher::<unstuck_msgs::FrictionStatsMsg>()
        .expect("publisher");
    let m = build::friction_stats(9).build();
    assert_eq!(
        p.send(&m).expect("send"),
        1,
        "the subscriber is connected at the first send"
    );
    assert_eq!(s.receive().expect("receive").map(|m| m.tick), Some(9));
}

#[test]
fn a_wait_shorter_than_a_microsecond_still_times_out() {
    // iceoryx2 waits on a socket with SO_RCVTIMEO, whose resolution is 1 µs; a remaining time
    // below that used to become 0 — "wait forever" — and a realtime bridge whose commands had
    // stopped hung there. Waits with every timeout from 0 to 3 µs, in a thread, must all end.
    let ns = namespace("w");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let ipc = Ipc::new("sub", &ns).expect("node");
        let s = ipc.subscriber::<StateMsg>().expect("subscriber");
        for i in 0..20_000u64 {
            let woke = s.wait(Duration::from_nanos(i % 3000)).expect("wait");
            assert!(!woke, "nothing is sent");
        }
        tx.send(()).expect("report");
    });
    assert!(
        rx.recv_timeout(Duration::from_secs(30)).is_ok(),
        "a short wait blocked"
    );
}

#[test]
fn a_short_wait_ends_at_its_timeout_not_a_scheduler_tick_later() {
    // A socket timeout (SO_RCVTIMEO, what iceoryx2 blocks on) is rounded up to whole scheduler
    // ticks: a 300 µs wait used to last 8 ms, and a realtime bridge whose command was late
    // slept through eight of its deadlines. The median of 41 waits (robust to a loaded
    // machine) must be well below one such tick.
    let ns = namespace("t");
    let ipc = Ipc::new("sub", &ns).expect("node");
    let s = ipc.subscriber::<StateMsg>().expect("subscriber");
    let mut took: Vec<Duration> = (0..41)
        .map(|_| {
            let t = std::time::Instant::now();
            assert!(!s.wait(Duration::from_micros(300)).expect("wait"));
            t.elapsed()
        })
        .collect();
    took.sort();
    assert!(took[0] >= Duration::from_micros(300), "{took:?}");
    assert!(took[20] < Duration::from_millis(4), "median {:?}", took[20]);
}

#[test]
fn a_polled_subscriber_counts_waits_and_reads_in_order() {
    let ns = namespace("p");
    let a = Ipc::new("pub", &ns).expect("node");
    let b = Ipc::new("obs", &ns).expect("node");
    let p = a.publisher::<StateMsg>().expect("publisher");
    let s = b.subscriber_polled::<StateMsg>().expect("subscriber");
    assert_eq!(
        a.subscriber_count::<StateMsg>().expect("count"),
        1,
        "it counts as a subscriber"
    );
    let t = Instant::now();
    assert!(!s.wait(Duration::from_millis(20)).expect("wait"));
    assert!(
        t.elapsed() >= Duration::from_millis(20),
        "a wait polls until its timeout"
    );
    for k in 0..3 {
        p.send(&StateMsg::zeroed(k)).expect("send");
    }
    assert!(s.wait(Duration::from_secs(1)).expect("wait"));
    let mut ticks = Vec::new();
    while let Some(m) = s.receive().expect("receive") {
        ticks.push(m.tick);
    }
    assert_eq!(ticks, vec![0, 1, 2]);
}
