//! Embeds the shipped weight files of the learned arms (`weights/*.bin`) in the binary, so
//! bench rows and fits never retrain and an installed binary needs no data directory.

use std::io::Write;

fn main() {
    let dir = std::path::Path::new(&std::env::var("CARGO_MANIFEST_DIR").unwrap()).join("weights");
    println!("cargo:rerun-if-changed=weights");
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.path())
                .filter(|p| p.extension().is_some_and(|x| x == "bin"))
                .collect()
        })
        .unwrap_or_default();
    names.sort();
    let out = std::path::Path::new(&std::env::var("OUT_DIR").unwrap()).join("shipped_weights.rs");
    let mut f = std::fs::File::create(out).unwrap();
    writeln!(f, "/// Shipped weight files: (name, bytes).").unwrap();
    writeln!(f, "pub static SHIPPED: &[(&str, &[u8])] = &[").unwrap();
    for p in names {
        println!("cargo:rerun-if-changed={}", p.display());
        let name = p.file_name().unwrap().to_string_lossy().to_string();
        writeln!(
            f,
            "    ({name:?}, include_bytes!({:?})),",
            p.display().to_string()
        )
        .unwrap();
    }
    writeln!(f, "];").unwrap();
}
