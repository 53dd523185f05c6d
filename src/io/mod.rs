//! File writers for looking at meshes and cells: VTK XML unstructured grids
//! (`.vtu`, for ParaView) and SVG drawings (for a browser).

pub mod svg;
pub mod vtu;

use crate::error::{Error, Result};

/// Writes `contents` to `path` atomically: to a temporary file beside it,
/// then renamed, so that a failure never leaves a half-written file.
pub fn write_atomic(path: &std::path::Path, contents: &[u8]) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, contents).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}
