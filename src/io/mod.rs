//! File writers for looking at meshes and cells: VTK XML unstructured grids
//! (`.vtu`, for ParaView) and SVG drawings (for a browser).

pub mod svg;
pub mod vtu;

use crate::error::{Error, Result};

/// One CSV field (RFC 4180): quoted, its quotes doubled, where it holds a
/// comma, a quote or a line break; as it is otherwise.
pub fn csv_field(t: &str) -> std::borrow::Cow<'_, str> {
    if t.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", t.replace('"', "\"\"")).into()
    } else {
        t.into()
    }
}

/// Writes `contents` to `path` atomically: to a temporary file beside it,
/// then renamed, so that a failure never leaves a half-written file.
pub fn write_atomic(path: &std::path::Path, contents: &[u8]) -> Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    std::fs::write(&tmp, contents).map_err(|e| Error::io(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| Error::io(path, e))
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_csv_field_is_quoted_where_it_must_be() {
        assert_eq!(super::csv_field("39 grains"), "39 grains");
        assert_eq!(super::csv_field("mu = 0.001, 39 grains"), "\"mu = 0.001, 39 grains\"");
        assert_eq!(super::csv_field("a \"b\""), "\"a \"\"b\"\"\"");
        assert_eq!(super::csv_field("two\nlines"), "\"two\nlines\"");
    }
}
