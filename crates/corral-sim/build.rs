//! Embeds every file of `config/robots/` (URDFs and their declarations) in the library, so the
//! built-in robots need no files at run time and adding a robot is adding a file pair: the list
//! is generated from the directory, not written in code.

use std::fmt::Write as _;
use std::path::Path;

fn main() {
    let manifest = std::env::var("CARGO_MANIFEST_DIR").unwrap_or_else(|_| ".".to_owned());
    let dir = Path::new(&manifest).join("../../config/robots");
    println!("cargo:rerun-if-changed={}", dir.display());
    let mut files: Vec<(String, String)> = Vec::new();
    if let Ok(entries) = std::fs::read_dir(&dir) {
        for entry in entries.flatten() {
            let path = entry.path();
            let Some(name) = path.file_name().and_then(|n| n.to_str()) else {
                continue;
            };
            if path.is_file() && (name.ends_with(".toml") || name.ends_with(".urdf")) {
                println!("cargo:rerun-if-changed={}", path.display());
                files.push((name.to_owned(), path.display().to_string()));
            }
        }
    }
    // Directory order is not stable; the embedded list is.
    files.sort();
    let mut out = String::from(
        "/// Every file of `config/robots/`, as `(file name, contents)`, sorted by name.\n\
         pub(crate) const EMBEDDED_ROBOT_FILES: &[(&str, &str)] = &[\n",
    );
    for (name, path) in &files {
        let _ = writeln!(out, "    ({name:?}, include_str!({path:?})),");
    }
    out.push_str("];\n");
    let out_dir = std::env::var("OUT_DIR").unwrap_or_else(|_| ".".to_owned());
    if let Err(e) = std::fs::write(Path::new(&out_dir).join("robots.rs"), out) {
        println!("cargo:warning=cannot write the embedded robot list: {e}");
        std::process::exit(1);
    }
}
