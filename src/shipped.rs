//! The shipped pretrained model (`weights/scve-pretrain.safetensors`, see docs/results.md),
//! found wherever the binary runs: a copy beside the executable wins (so a replaced file
//! is used), else the copy embedded in the binary at build time, unpacked once into the
//! user's cache folder (checkpoints are read from files). After `cargo install --path .`,
//! `scve infer` works from any folder.

use std::path::{Path, PathBuf};

/// The file's name, in the repository's `weights/` and beside an executable.
pub const FILE: &str = "scve-pretrain.safetensors";

/// The model as built into this binary.
const EMBEDDED: &[u8] = include_bytes!("../weights/scve-pretrain.safetensors");

/// FNV-1a over `bytes`: names the unpacked copy after its contents, so binaries built
/// with different models never read each other's.
fn fingerprint(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325u64, |h, &b| (h ^ b as u64).wrapping_mul(0x0100_0000_01b3))
}

/// The folder the embedded copy is unpacked into: `$XDG_CACHE_HOME/scve`, else
/// `$HOME/.cache/scve`, else the system's temporary folder.
fn cache_dir() -> PathBuf {
    let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    var("XDG_CACHE_HOME")
        .or_else(|| var("HOME").map(|h| h.join(".cache")))
        .unwrap_or_else(std::env::temp_dir)
        .join("scve")
}

/// A copy beside the executable: `DIR/scve-pretrain.safetensors` or
/// `DIR/weights/scve-pretrain.safetensors`.
fn beside_executable() -> Option<PathBuf> {
    let exe = std::env::current_exe().ok()?;
    let dir = exe.parent()?;
    [dir.join(FILE), dir.join("weights").join(FILE)].into_iter().find(|p| p.is_file())
}

/// Unpacks the embedded model into `dir` (atomically, once per content) and returns
/// its path.
fn unpack(dir: &Path) -> Result<PathBuf, String> {
    let path = dir.join(format!("scve-pretrain-{:016x}.safetensors", fingerprint(EMBEDDED)));
    let current = std::fs::metadata(&path).is_ok_and(|m| m.len() == EMBEDDED.len() as u64);
    if !current {
        std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e} (unpacking the shipped model)", dir.display()))?;
        autograd::io::write_atomic(&path, EMBEDDED).map_err(|e| format!("{e} (unpacking the shipped model)"))?;
    }
    Ok(path)
}

/// The shipped model's file: beside the executable, else the embedded copy unpacked.
pub fn weights() -> Result<PathBuf, String> {
    match beside_executable() {
        Some(p) => Ok(p),
        None => unpack(&cache_dir()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_model_unpacks_once_and_reads_as_the_repository_file() {
        let dir = std::env::temp_dir().join(format!("scve-shipped-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let p = unpack(&dir).unwrap();
        let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("weights").join(FILE);
        assert_eq!(std::fs::read(&p).unwrap(), std::fs::read(repo).unwrap());
        let modified = std::fs::metadata(&p).unwrap().modified().unwrap();
        assert_eq!(unpack(&dir).unwrap(), p, "the same contents, the same file");
        assert_eq!(std::fs::metadata(&p).unwrap().modified().unwrap(), modified, "not rewritten");
        // a torn copy (a kill mid-write cannot make one: the write is atomic; a full disk
        // earlier might) is replaced
        std::fs::write(&p, b"torn").unwrap();
        assert_eq!(std::fs::read(unpack(&dir).unwrap()).unwrap().len(), EMBEDDED.len());
        assert_ne!(fingerprint(b"a"), fingerprint(b"b"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
