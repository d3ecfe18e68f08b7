//! The command line: `unstuck-fci [--arm panda|fr3] [--address IP] [--clock realtime|lockstep]
//! [--q0 Q] [--config FILE] [--print-default-config] [--check-config]`.

use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use clap::Parser;

use crate::config::{parse_address, parse_q, Clock, FciConfig, InputError};
use crate::server::{Server, StartError};

/// A Franka robot on loopback: the FCI wire protocol in front of the unstuck simulator, a Panda
/// (version 5: libfranka 0.9 clients) or an FR3 (version 10: libfranka 0.18–0.21). Clients
/// connect to ADDRESS (TCP port 1337).
#[derive(Debug, Parser)]
#[command(name = "unstuck-fci", version)]
pub struct Cli {
    /// panda (FCI protocol version 5) or fr3 (version 10) [default: panda]
    #[arg(long, value_name = "ARM")]
    pub arm: Option<String>,
    /// IPv4 loopback address to listen on (port 1337) [default: 127.0.0.1]
    #[arg(long, value_name = "IP")]
    pub address: Option<String>,
    /// realtime (a state every 1 ms of wall clock) or lockstep (deterministic: the physics steps
    /// once per command during a motion) [default: realtime]
    #[arg(long, value_name = "CLOCK")]
    pub clock: Option<String>,
    /// Initial joint positions: 7 comma-separated radians [default: the paper's eq. (22)]
    #[arg(long, value_name = "Q", allow_hyphen_values = true)]
    pub q0: Option<String>,
    /// A TOML file; its [fci] section (address, clock, lockstep_timeout, [fci.sim]) is read,
    /// flags override it
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print [fci] with every default and exit
    #[arg(long)]
    pub print_default_config: bool,
    /// Check the config (file and flags), print `config ok` and exit
    #[arg(long)]
    pub check_config: bool,
}

impl Cli {
    /// The config the flags and the file make.
    pub fn config(&self) -> Result<FciConfig, InputError> {
        let mut c = match &self.config {
            Some(p) => FciConfig::from_file(p)?,
            None => FciConfig::default(),
        };
        if let Some(a) = &self.arm {
            c.arm = a
                .parse()
                .map_err(|e: unstuck_model::UnknownArm| InputError::new("--arm", e.to_string()))?;
        }
        if let Some(a) = &self.address {
            parse_address(a, "--address")?;
            c.address = a.clone();
        }
        if let Some(k) = &self.clock {
            c.clock = Clock::parse(k).ok_or_else(|| {
                InputError::new("--clock", format!("{k:?} is not one of realtime, lockstep"))
            })?;
        }
        if let Some(q) = &self.q0 {
            c.sim.q0 = parse_q(q, "--q0")?;
            crate::config::check_q0(c.arm, &c.sim.q0, "--q0")?;
        }
        c.validate()?;
        Ok(c)
    }
}

fn init_logging() {
    use std::io::IsTerminal;
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::stderr().is_terminal())
        .try_init();
}

fn bad_input(e: impl std::fmt::Display) -> ExitCode {
    eprintln!("unstuck-fci: {e}");
    ExitCode::from(2)
}

/// The binary's main: parses the flags, runs the server until SIGINT/SIGTERM.
pub fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(e.kind(), ErrorKind::DisplayHelp | ErrorKind::DisplayVersion) {
                print!("{e}");
                return ExitCode::SUCCESS;
            }
            let text = e.to_string();
            let line = text.lines().next().unwrap_or("bad arguments");
            return bad_input(line.trim_start_matches("error: "));
        }
    };
    if cli.print_default_config {
        print!("{}", FciConfig::default().to_toml());
        return ExitCode::SUCCESS;
    }
    let config = match cli.config() {
        Ok(c) => c,
        Err(e) => return bad_input(e),
    };
    if cli.check_config {
        println!("config ok");
        return ExitCode::SUCCESS;
    }
    init_logging();
    let signaled = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        if let Err(e) = signal_hook::flag::register(sig, signaled.clone()) {
            eprintln!("unstuck-fci: cannot install the signal handler: {e}");
            return ExitCode::from(1);
        }
    }
    let server = match Server::start(config) {
        Ok(s) => s,
        Err(StartError::Input(e)) => return bad_input(e),
        Err(e) => {
            eprintln!("unstuck-fci: {e}");
            return ExitCode::from(1);
        }
    };
    while !signaled.load(Ordering::SeqCst) {
        if server.is_finished() {
            tracing::error!("the robot thread ended unexpectedly");
            return ExitCode::from(1);
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    tracing::info!("signal received: stopping the arm");
    server.stop();
    ExitCode::SUCCESS
}
