//! Writes one file per sample frame of `messages/tests/common` into
//! `fuzz/corpus/decode/`, named `seed-<kind>-<n>` (run from the repository root).

use std::path::Path;

#[path = "../../../messages/tests/common/mod.rs"]
#[allow(dead_code, unused_imports)]
mod common;

fn main() -> std::io::Result<()> {
    let dir = Path::new("fuzz/corpus/decode");
    std::fs::create_dir_all(dir)?;
    for (n, (kind, bytes)) in common::samples().into_iter().enumerate() {
        let name = format!("seed-{kind:?}-{n:02}");
        std::fs::write(dir.join(&name), &bytes)?;
        println!("{name}: {} bytes", bytes.len());
    }
    Ok(())
}
