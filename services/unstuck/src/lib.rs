//! The `unstuck` crate's library: the launcher ([`launch`], ARCHITECTURE §2.3) and what a run
//! is made of: scenarios ([`scenario`], §12), pose goals ([`pose`]), soaks ([`soak`]), the
//! run's summary ([`summary`], §11.3) and the command line's joint vectors ([`args`]). The
//! `unstuck` command line (`src/main.rs`) is built on it: `unstuck run` is [`launch::run`], and
//! the experiments and benches run its scenarios.

/// `println!` that ends the process quietly when stdout is closed (`unstuck model … | head`),
/// instead of panicking on the broken pipe.
#[macro_export]
macro_rules! out {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        if writeln!(std::io::stdout(), $($t)*).is_err() {
            std::process::exit(0);
        }
    }};
}

pub mod args;
pub mod launch;
pub mod pose;
pub mod rng;
pub mod scenario;
pub mod soak;
pub mod summary;
pub mod teach;
