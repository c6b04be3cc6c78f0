//! Recording a run and playing it back: the capture of every topic of a live run (`capture`),
//! the messages and the schemas derived from them (`messages`, `foxglove`), the MCAP writer
//! thread (`file`), the replay of a recording onto iceoryx2 (`replay`), and the check of a
//! recording against its schemas (`check`).

pub mod capture;
pub mod check;
pub mod file;
pub mod foxglove;
pub mod messages;
pub mod replay;

use common::process::{exit_code, Failure, RunError, StageError};
use std::path::PathBuf;

/// What can go wrong in recording a run or playing one back.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error("recording: {what}")]
    Mcap {
        what: String,
        #[source]
        source: mcap::McapError,
    },
    /// The writer thread is gone (it failed earlier and said why in the log).
    #[error("recording: encoding a {topic} message")]
    Encode {
        topic: String,
        #[source]
        source: serde_json::Error,
    },
    #[error("recording: the MCAP writer stopped")]
    WriterStopped,
    #[error("recording: the MCAP writer panicked")]
    WriterPanicked,
    #[error("the recorder thread ended before it was ready")]
    RecorderNotReady,
    #[error("the recorder thread panicked")]
    RecorderPanicked,
    /// A recording that cannot be played back; `what` names the part.
    #[error("{}: {what}", path.display())]
    Unreadable { path: PathBuf, what: String },
    /// A message that does not decode as its topic's type; `field` is where in it (empty: the
    /// message as a whole; `robots[1]` for the object a field is missing from).
    #[error(
        "{}: the {topic} message at log time {log_time} ns does not decode{}",
        path.display(),
        if field.is_empty() { String::new() } else { format!(" at `{field}`") }
    )]
    Message {
        path: PathBuf,
        topic: String,
        log_time: u64,
        field: String,
        #[source]
        source: serde_json::Error,
    },
}

impl Failure for RecordError {
    fn exit_code(&self) -> i32 {
        exit_code::FAILURE
    }
}

impl From<RecordError> for RunError {
    fn from(e: RecordError) -> Self {
        RunError::Stage(StageError::new(e))
    }
}
