//! Generates the slim MAVLink dialect (`mavlink/sagscope.xml`) with `mavlink-bindgen` when the
//! `std` feature (the MAVLink carrier) is on.

fn main() {
    println!("cargo:rerun-if-changed=mavlink/sagscope.xml");
    println!("cargo:rerun-if-changed=mavlink/minimal.xml");
    println!("cargo:rerun-if-changed=build.rs");
    // The generated dialect has `cfg_attr(feature = ...)` for features of the mavlink crate.
    println!("cargo::rustc-check-cfg=cfg(feature, values(\"serde\", \"arbitrary\", \"ts-rs\"))");
    #[cfg(feature = "std")]
    generate();
}

#[cfg(feature = "std")]
fn generate() {
    use std::path::PathBuf;

    let manifest_dir =
        PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").expect("CARGO_MANIFEST_DIR"));
    let out_dir = PathBuf::from(std::env::var("OUT_DIR").expect("OUT_DIR")).join("mavlink");
    std::fs::create_dir_all(&out_dir).expect("create OUT_DIR/mavlink");
    let xml = manifest_dir.join("mavlink").join("sagscope.xml");
    let generated =
        mavlink_bindgen::generate(mavlink_bindgen::XmlDefinitions::Files(vec![xml]), &out_dir)
            .expect("mavlink-bindgen failed on mavlink/sagscope.xml");
    // The generated module opens with inner attributes, which `include!` cannot take inside a
    // module body: turn them into nothing (the including module carries the allows).
    for binding in generated.bindings {
        let text = std::fs::read_to_string(&binding.rust_module).expect("read generated dialect");
        // Unformatted bindgen output spells inner attributes `# ! [`.
        let text = strip_inner_attributes(&text.replace("# ! [", "#!["));
        std::fs::write(out_dir.join("sagscope_dialect.rs"), text).expect("write dialect");
    }
}

/// Remove every inner attribute `#![...]` (tokens may be spaced: `# ! [ ... ]`) from generated
/// code, matching brackets.
#[cfg(feature = "std")]
fn strip_inner_attributes(text: &str) -> String {
    let bytes = text.as_bytes();
    let mut out = String::with_capacity(text.len());
    let mut copied = 0;
    let mut i = 0;
    while i < bytes.len() {
        if bytes[i] == b'#' {
            let mut j = i + 1;
            while j < bytes.len() && bytes[j].is_ascii_whitespace() {
                j += 1;
            }
            if j < bytes.len() && bytes[j] == b'!' {
                j += 1;
                while j < bytes.len() && bytes[j].is_ascii_whitespace() {
                    j += 1;
                }
                if j < bytes.len() && bytes[j] == b'[' {
                    let mut depth = 0usize;
                    let mut in_string = false;
                    let mut k = j;
                    while k < bytes.len() {
                        match bytes[k] {
                            b'\\' if in_string => k += 1,
                            b'"' => in_string = !in_string,
                            b'[' if !in_string => depth += 1,
                            b']' if !in_string => {
                                depth -= 1;
                                if depth == 0 {
                                    break;
                                }
                            }
                            _ => {}
                        }
                        k += 1;
                    }
                    out.push_str(&text[copied..i]);
                    copied = (k + 1).min(bytes.len());
                    i = copied;
                    continue;
                }
            }
        }
        i += 1;
    }
    out.push_str(&text[copied..]);
    out
}
