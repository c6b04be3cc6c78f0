//! Recording a run and playing it back: the capture of every topic of a live run (`capture`),
//! their MCAP encoding, schemas and writer thread (`file`), and the replay of a recording onto
//! iceoryx2 (`replay`).

pub mod capture;
pub mod file;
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
