//! The arguments every process binary takes (DESIGN §4).

use std::path::PathBuf;

/// `--config FILE`, `--print-default-config`, `--namespace NAME`.
#[derive(Debug, Clone, clap::Args)]
pub struct ProcessArgs {
    /// The stack's TOML config file (a section per process; every field has a default).
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print this process's default config sections and exit.
    #[arg(long)]
    pub print_default_config: bool,
    /// Override `[stack] namespace` (which stack's shared memory to join).
    #[arg(long, value_name = "NAME")]
    pub namespace: Option<String>,
}
