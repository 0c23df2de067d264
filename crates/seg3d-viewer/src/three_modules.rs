//! The vendored three.js ES modules, inlined into one HTML page.
//!
//! A page with no network cannot load `three.module.js` from a URL, and an
//! inline `<script type="module">` cannot be imported by another module. So
//! each module's source goes into a `<script type="text/plain"
//! data-module="NAME">` element; a small classic script (in the page
//! template) turns each into a `blob:` URL and installs an import map from
//! `NAME` to that URL before any module runs. Blob URLs have no directory
//! to resolve `'./three.core.js'` against, so relative imports are renamed
//! to the bare names of the modules they point at when the page is written.

use std::io::{self, Write};
use std::sync::OnceLock;

/// One vendored module: the name the import map gives it, its path inside
/// the npm package, and its source.
struct Module {
    name: &'static str,
    path: &'static str,
    source: &'static str,
}

macro_rules! vendored {
    ($name:literal, $path:literal) => {
        Module { name: $name, path: $path, source: include_str!(concat!("../vendor/three/", $path)) }
    };
}

/// In dependency order (a module after those it imports), so the page
/// reads top to bottom.
const MODULES: [Module; 7] = [
    vendored!("three/build/three.core.js", "build/three.core.js"),
    vendored!("three", "build/three.module.js"),
    vendored!("three/addons/controls/OrbitControls.js", "examples/jsm/controls/OrbitControls.js"),
    vendored!("three/addons/renderers/CSS2DRenderer.js", "examples/jsm/renderers/CSS2DRenderer.js"),
    vendored!("three/addons/lines/LineSegmentsGeometry.js", "examples/jsm/lines/LineSegmentsGeometry.js"),
    vendored!("three/addons/lines/LineMaterial.js", "examples/jsm/lines/LineMaterial.js"),
    vendored!("three/addons/lines/LineSegments2.js", "examples/jsm/lines/LineSegments2.js"),
];

/// The package path that `spec` (`./x.js` or `../y/x.js`) names from the
/// module at package path `from`.
fn join(from: &str, spec: &str) -> String {
    let mut parts: Vec<&str> = from.split('/').collect();
    parts.pop();
    for seg in spec.split('/') {
        match seg {
            "." => {}
            ".." => {
                parts.pop();
            }
            s => parts.push(s),
        }
    }
    parts.join("/")
}

/// `source` with every `from './x.js'` / `from '../x.js'` that names a
/// vendored module replaced by `from 'NAME'`.
fn with_bare_imports(module: &Module) -> String {
    const FROM: &str = "from '";
    let src = module.source;
    let mut out = String::with_capacity(src.len());
    let mut rest = src;
    while let Some(at) = rest.find(FROM) {
        let (head, tail) = rest.split_at(at + FROM.len());
        out.push_str(head);
        rest = tail;
        let Some(end) = rest.find('\'') else { break };
        let spec = &rest[..end];
        if spec.starts_with("./") || spec.starts_with("../") {
            let target = join(module.path, spec);
            if let Some(m) = MODULES.iter().find(|m| m.path == target) {
                out.push_str(m.name);
                rest = &rest[end..];
            }
        }
    }
    out.push_str(rest);
    out
}

/// Writes one `<script type="text/plain" data-module="NAME">` element per
/// vendored module.
pub(crate) fn write_module_scripts(w: &mut impl Write) -> io::Result<()> {
    // Renamed once per process: a sequence writes a page per frame.
    static RENAMED: OnceLock<Vec<String>> = OnceLock::new();
    let renamed = RENAMED.get_or_init(|| MODULES.iter().map(with_bare_imports).collect());
    for (m, source) in MODULES.iter().zip(renamed) {
        writeln!(w, "<script type=\"text/plain\" data-module=\"{}\">", m.name)?;
        w.write_all(source.as_bytes())?;
        w.write_all(b"\n</script>\n")?;
    }
    Ok(())
}

/// Bytes of vendored JavaScript (before renaming imports).
pub(crate) fn vendored_bytes() -> usize {
    MODULES.iter().map(|m| m.source.len()).sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every specifier after `from '` in `src`.
    fn specifiers(src: &str) -> Vec<&str> {
        src.split("from '").skip(1).filter_map(|t| t.split('\'').next()).collect()
    }

    #[test]
    fn every_import_names_a_vendored_module_once_rewritten() {
        for m in &MODULES {
            let rewritten = with_bare_imports(m);
            for spec in specifiers(&rewritten) {
                assert!(
                    MODULES.iter().any(|t| t.name == spec),
                    "{} imports {spec:?}, which is not among the vendored modules",
                    m.path
                );
            }
        }
    }

    #[test]
    fn relative_imports_are_renamed_and_nothing_else_changes() {
        let module_js = &MODULES[1];
        let rewritten = with_bare_imports(module_js);
        // three.module.js imports and re-exports from './three.core.js': two lines.
        assert_eq!(specifiers(module_js.source).iter().filter(|s| **s == "./three.core.js").count(), 2);
        assert_eq!(specifiers(&rewritten).iter().filter(|s| **s == "three/build/three.core.js").count(), 2);
        assert_eq!(
            rewritten.replace("'three/build/three.core.js'", "'./three.core.js'"),
            module_js.source,
            "only the import specifiers may change"
        );
        let lines = MODULES.iter().find(|m| m.name.ends_with("LineSegments2.js")).unwrap();
        let specs = specifiers(&with_bare_imports(lines)).join(" ");
        // The last one is in the file's doc comment (an example import of itself).
        assert_eq!(
            specs,
            "three three/addons/lines/LineSegmentsGeometry.js three/addons/lines/LineMaterial.js \
             three/addons/lines/LineSegments2.js"
        );
    }

    #[test]
    fn modules_come_after_what_they_import() {
        for (i, m) in MODULES.iter().enumerate() {
            // Doc comments show an import of the file itself; skip those.
            for spec in specifiers(&with_bare_imports(m)).into_iter().filter(|s| *s != m.name) {
                let j = MODULES.iter().position(|t| t.name == spec).unwrap();
                assert!(j < i, "{} imports {spec}, listed after it", m.name);
            }
        }
    }

    #[test]
    fn no_source_can_end_its_script_element_early() {
        // The HTML parser ends a script element's raw text at `</script`
        // (any case), and `<!--` followed by `<script` changes how it
        // looks for the end; neither may appear in inlined text.
        for m in &MODULES {
            let lower = m.source.to_ascii_lowercase();
            assert!(!lower.contains("</script"), "{} contains </script", m.path);
            assert!(!lower.contains("<!--"), "{} contains <!--", m.path);
        }
    }

    #[test]
    fn join_resolves_dot_segments() {
        assert_eq!(
            join("examples/jsm/lines/LineSegments2.js", "./LineMaterial.js"),
            "examples/jsm/lines/LineMaterial.js"
        );
        assert_eq!(join("examples/jsm/lines/A.js", "../controls/B.js"), "examples/jsm/controls/B.js");
        assert_eq!(join("build/three.module.js", "./three.core.js"), "build/three.core.js");
    }
}
