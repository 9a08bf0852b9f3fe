//! Data: the synthetic generator, image and disparity files (PFM, PNG), list files and
//! datasets, batches, training augmentation, and errors that name the file at fault.

pub mod augment;
pub mod dataset;
pub mod image_io;
pub mod lists;
pub mod loader;
pub mod pfm;
pub mod synth_files;
pub mod synthetic;

use std::fmt;
use std::path::{Path, PathBuf};

/// An error reading or writing data, naming the file (or list line) at fault.
#[derive(Debug)]
pub struct DataError {
    pub path: PathBuf,
    pub msg: String,
}

impl DataError {
    pub fn io(path: &Path, e: std::io::Error) -> Self {
        DataError { path: path.into(), msg: e.to_string() }
    }
    pub fn format(path: &Path, msg: impl Into<String>) -> Self {
        DataError { path: path.into(), msg: msg.into() }
    }
}

impl fmt::Display for DataError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}: {}", self.path.display(), self.msg)
    }
}

impl std::error::Error for DataError {}
