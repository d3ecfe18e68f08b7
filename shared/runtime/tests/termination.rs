//! SIGTERM followed by SIGCONT still stops a process. A test binary of its own: the request is
//! process-wide, and every other test in the binary would see it.

#![allow(unsafe_code)] // libc::raise: the signals in a known order

use unstuck_runtime::Ipc;

#[test]
fn sigterm_then_sigcont_is_still_a_shutdown_request() {
    let ns = unstuck_testkit::namespace("term");
    let ipc = Ipc::new("term", &ns).expect("node");
    assert!(!ipc.shutdown_requested(), "no signal yet");
    // The order pending signals are delivered in (lowest number first) when the launcher
    // sends SIGCONT, then SIGTERM, to a sleeping process: iceoryx2 alone keeps only the last,
    // SIGCONT, and would report no termination request.
    // SAFETY: raise runs the installed handlers synchronously in this thread.
    unsafe {
        libc::raise(libc::SIGTERM);
        libc::raise(libc::SIGCONT);
    }
    assert!(ipc.shutdown_requested(), "SIGTERM was lost behind SIGCONT");
    assert!(ipc.shutdown_requested(), "the request stays");
}
