//! A plain file descriptor (a pipe) that a [`WaitLoop`](crate::WaitLoop) can wait on next
//! to the wake-ups, so a process that reads commands from its standard input sleeps on
//! both at once.

use iceoryx2_bb_posix::file_descriptor::{FileDescriptor, FileDescriptorBased};
use iceoryx2_bb_posix::file_descriptor_set::SynchronousMultiplexing;

/// A readable file descriptor this process does not own (it is never closed here).
#[derive(Debug)]
pub struct InputFd {
    fd: FileDescriptor,
}

impl InputFd {
    /// Standard input, or `None` if it is closed.
    pub fn stdin() -> Option<InputFd> {
        FileDescriptor::non_owning_new(0).map(|fd| InputFd { fd })
    }
}

impl FileDescriptorBased for InputFd {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for InputFd {}
