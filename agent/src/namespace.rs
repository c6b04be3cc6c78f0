//! An emulated host's own namespaces (docs/hosts.md, "Namespaces"): the network namespace the
//! station made for it, and a mount namespace of its own with a private `/dev/shm` and iceoryx2
//! root, so that its processes share no memory with another host's and reach them only through
//! Zenoh. Entered first thing, before the agent starts a thread: every thread and child it
//! makes afterwards is inside.

use common::process::RunError;
use std::ffi::CString;
use std::os::fd::AsRawFd;
use std::path::Path;

fn failed(what: String) -> RunError {
    RunError::Io {
        what,
        source: std::io::Error::last_os_error(),
    }
}

pub fn enter(netns: &str, iox_root: &Path) -> Result<(), RunError> {
    let path = Path::new("/run/netns").join(netns);
    let ns = std::fs::File::open(&path).map_err(RunError::io(format!(
        "opening the network namespace {}",
        path.display()
    )))?;
    // SAFETY: setns, unshare and mount take valid descriptors and NUL-terminated strings, and
    // touch no memory of ours.
    unsafe {
        if libc::setns(ns.as_raw_fd(), libc::CLONE_NEWNET) != 0 {
            return Err(failed(format!("entering the network namespace {netns}")));
        }
        if libc::unshare(libc::CLONE_NEWNS) != 0 {
            return Err(failed("making a mount namespace".into()));
        }
    }
    // Mounts made here must not propagate back to the station's namespace.
    mount(None, Path::new("/"), None, libc::MS_REC | libc::MS_PRIVATE)?;
    std::fs::create_dir_all(iox_root)
        .map_err(RunError::io(format!("creating {}", iox_root.display())))?;
    for dir in [Path::new("/dev/shm"), iox_root] {
        mount(Some("tmpfs"), dir, Some("tmpfs"), 0)?;
    }
    tracing::info!(netns, "in the host's own network and mount namespaces");
    Ok(())
}

fn mount(
    source: Option<&str>,
    target: &Path,
    fstype: Option<&str>,
    flags: libc::c_ulong,
) -> Result<(), RunError> {
    let c = |s: &str| CString::new(s).map_err(|_| RunError::Usage(format!("{s:?} has a NUL")));
    let source = source.map(c).transpose()?;
    let fstype = fstype.map(c).transpose()?;
    let target_c = c(&target.to_string_lossy())?;
    let ptr = |s: &Option<CString>| s.as_ref().map_or(std::ptr::null(), |s| s.as_ptr());
    // SAFETY: every pointer is null or a NUL-terminated string that outlives the call.
    let r = unsafe {
        libc::mount(
            ptr(&source),
            target_c.as_ptr(),
            ptr(&fstype),
            flags,
            std::ptr::null(),
        )
    };
    if r != 0 {
        return Err(failed(format!(
            "mounting {} on {}",
            fstype
                .as_ref()
                .map_or("(remount)".into(), |f| f.to_string_lossy().to_string()),
            target.display()
        )));
    }
    Ok(())
}
