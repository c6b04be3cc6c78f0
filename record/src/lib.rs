//! Recording a run and playing it back: the capture of every topic of a live run (`capture`),
//! their MCAP encoding, schemas and writer thread (`file`), and the replay of a recording onto
//! iceoryx2 (`replay`).

pub mod capture;
pub mod file;
pub mod replay;
