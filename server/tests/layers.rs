//! The server's modules form layers (docs/architecture.md): each may use only
//! the modules below it, so there is no import cycle. This reads every source
//! file and checks each `crate::<module>` path against that order.

use std::path::Path;

/// Lowest first. `server` (the binary's wiring) sits on top of everything.
const LAYERS: [&[&str]; 7] = [&["nn", "store"], &["metrics"], &["spec"], &["irl"], &["learn"], &["jobs"], &["api"]];

fn layer_of(module: &str) -> Option<usize> {
    LAYERS.iter().position(|layer| layer.contains(&module))
}

/// The `crate::<module>` names a source text mentions, comments included, since
/// a doc link to a module above is a dependency in spirit too.
fn mentioned_modules(text: &str) -> Vec<String> {
    let mut found = Vec::new();
    let mut rest = text;
    while let Some(i) = rest.find("crate::") {
        rest = &rest[i + "crate::".len()..];
        let name: String = rest.chars().take_while(|c| c.is_ascii_lowercase() || *c == '_').collect();
        if !name.is_empty() {
            found.push(name);
        }
    }
    found
}

fn files_under(dir: &Path, out: &mut Vec<std::path::PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap() {
        let path = entry.unwrap().path();
        if path.is_dir() {
            files_under(&path, out);
        } else if path.extension().is_some_and(|e| e == "rs") {
            out.push(path);
        }
    }
}

#[test]
fn every_module_uses_only_the_layers_below_it() {
    let src = Path::new(env!("CARGO_MANIFEST_DIR")).join("src");
    let mut files = Vec::new();
    files_under(&src, &mut files);
    let mut broken = Vec::new();
    for file in &files {
        let relative = file.strip_prefix(&src).unwrap();
        let top = relative.components().next().unwrap().as_os_str().to_string_lossy().trim_end_matches(".rs").to_string();
        let Some(own) = layer_of(&top) else { continue };
        let text = std::fs::read_to_string(file).unwrap();
        for used in mentioned_modules(&text) {
            if layer_of(&used).is_some_and(|l| l >= own) && used != top {
                broken.push(format!("{} uses crate::{used}", relative.display()));
            }
        }
    }
    broken.sort();
    broken.dedup();
    assert!(broken.is_empty(), "uses of a module in the same or a higher layer:\n{}", broken.join("\n"));
}

#[test]
fn the_check_sees_an_upward_use() {
    assert_eq!(mentioned_modules("use crate::jobs::service::Service; // crate::learn"), ["jobs", "learn"]);
    assert!(layer_of("learn") > layer_of("irl") && layer_of("api") > layer_of("jobs"));
    assert_eq!(layer_of("server"), None);
}

#[test]
fn every_module_of_the_crate_has_a_layer() {
    let lib = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("src/lib.rs")).unwrap();
    for line in lib.lines().filter_map(|l| l.strip_prefix("pub mod ")) {
        let module = line.trim_end_matches(';');
        assert!(module == "server" || layer_of(module).is_some(), "module `{module}` has no layer in LAYERS");
    }
}
