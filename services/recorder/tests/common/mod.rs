//! Shared helpers: start the real binary, read its stderr, decode an `.rrd` again.

#![allow(dead_code)]

use std::collections::BTreeMap;
use std::io::BufReader;
use std::path::{Path, PathBuf};
use std::process::Child;
use std::sync::mpsc;

use rerun::log::{Chunk, LogMsg};

pub const BIN: &str = env!("CARGO_BIN_EXE_unstuck-recorder");
// Not every test file uses all of them.
#[allow(unused_imports)]
pub use unstuck_testkit::{drain_lines, namespace, wait_exit, wait_for_line};

pub fn temp_file(tag: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("unstuck-recorder-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(format!("{tag}.rrd"))
}

/// Starts the recorder binary and forwards its stderr lines to a channel.
pub fn start(args: &[&str]) -> (Child, mpsc::Receiver<String>) {
    unstuck_testkit::start(BIN, args)
}

/// What a decoded recording holds.
#[derive(Debug, Default)]
pub struct Decoded {
    /// Temporal rows per entity of the recording store.
    pub rows: BTreeMap<String, usize>,
    /// Static rows per entity of the recording store.
    pub static_rows: BTreeMap<String, usize>,
    /// Messages of the blueprint store.
    pub blueprint_msgs: usize,
    /// Messages decoded.
    pub messages: usize,
    /// The decoder's error, if it stopped on one (a truncated last message).
    pub error: Option<String>,
    /// Timelines seen on temporal chunks.
    pub timelines: std::collections::BTreeSet<String>,
}

impl Decoded {
    pub fn rows(&self, entity: &str) -> usize {
        self.rows.get(entity).copied().unwrap_or(0)
    }
}

/// Decodes every complete message of an `.rrd` file with Rerun's own decoder.
pub fn decode(path: &Path) -> Decoded {
    let file = std::fs::File::open(path).expect("open rrd");
    let mut out = Decoded::default();
    let messages = re_log_encoding::Decoder::<LogMsg>::decode_lazy(BufReader::new(file));
    for msg in messages {
        let msg = match msg {
            Ok(m) => m,
            Err(e) => {
                out.error = Some(e.to_string());
                break;
            }
        };
        out.messages += 1;
        match &msg {
            LogMsg::ArrowMsg(store, arrow) => {
                if store.kind() == rerun::StoreKind::Blueprint {
                    out.blueprint_msgs += 1;
                    continue;
                }
                let chunk = Chunk::from_arrow_msg(arrow).expect("chunk");
                let entity = chunk.entity_path().to_string();
                let entity = entity.trim_start_matches('/').to_string();
                if chunk.is_static() {
                    *out.static_rows.entry(entity).or_default() += chunk.num_rows();
                } else {
                    for t in chunk.timelines().keys() {
                        out.timelines.insert(t.to_string());
                    }
                    *out.rows.entry(entity).or_default() += chunk.num_rows();
                }
            }
            LogMsg::SetStoreInfo(info) => {
                if info.info.store_id.kind() == rerun::StoreKind::Blueprint {
                    out.blueprint_msgs += 1;
                }
            }
            LogMsg::BlueprintActivationCommand(_) => out.blueprint_msgs += 1,
        }
    }
    out
}
