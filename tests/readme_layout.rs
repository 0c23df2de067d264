//! README's *Layout* against the tree: every folder it names exists, every crate of the workspace
//! has a line, and every module file of every source folder is named in its folder's line, so the
//! map cannot fall behind the house (it listed 9 of the 14 files in `layers/` once).

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// One line of the layout: a path and the words that describe it.
struct Entry {
    path: PathBuf,
    words: BTreeSet<String>,
}

fn repo() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

/// The `text` block under `## Layout`: entries with their indented sub-entries' paths joined to
/// their parents' (to a crate's `src/` under a crate's line), continuation lines added to the
/// entry above. Paths are relative to `root`.
fn layout(readme: &str, root: &Path) -> Vec<Entry> {
    let section = readme.split("\n## Layout\n").nth(1).expect("README has a ## Layout section");
    let block = section.split("```text\n").nth(1).and_then(|b| b.split("\n```").next()).expect("a text block");
    let mut entries: Vec<Entry> = Vec::new();
    let mut parents: Vec<(usize, PathBuf)> = Vec::new();
    for line in block.lines() {
        let indent = line.len() - line.trim_start().len();
        let rest = line.trim_start();
        let first = rest.split_whitespace().next().unwrap_or("");
        let is_entry = indent < 20 && (first.ends_with('/') || first.contains('.'));
        if !is_entry {
            let last = entries.last_mut().expect("a continuation line follows an entry");
            last.words.extend(words(rest));
            continue;
        }
        parents.retain(|(i, _)| *i < indent);
        let base = parents.last().map(|(_, p)| p.clone()).unwrap_or_default();
        // `models/ training/`: several paths share one description.
        let paths: Vec<&str> = rest.split(' ').take_while(|t| t.ends_with('/')).collect();
        let paths = if paths.is_empty() { vec![first] } else { paths };
        let described = words(rest);
        for p in &paths {
            entries.push(Entry { path: base.join(p), words: described.clone() });
        }
        let parent = base.join(paths[0]);
        let is_crate = root.join(&parent).join("Cargo.toml").is_file() && root.join(&parent).join("src").is_dir();
        parents.push((indent, if is_crate { parent.join("src") } else { parent }));
    }
    entries
}

fn words(text: &str) -> BTreeSet<String> {
    text.split(|c: char| !(c.is_ascii_alphanumeric() || c == '_')).filter(|w| !w.is_empty()).map(String::from).collect()
}

/// The folder whose `.rs` files an entry must name: a crate's `src/`, or a folder inside one.
fn module_dir(root: &Path, entry: &Path) -> Option<PathBuf> {
    let dir = root.join(entry);
    if dir.join("Cargo.toml").is_file() && dir.join("src").is_dir() {
        return Some(dir.join("src"));
    }
    let in_src = entry.components().any(|c| c.as_os_str() == "src");
    (in_src && dir.is_dir()).then_some(dir)
}

/// `.rs` stems (but lib, main and mod) and the subfolders holding `.rs` files.
fn modules(dir: &Path) -> (Vec<String>, Vec<String>) {
    let (mut files, mut folders) = (Vec::new(), Vec::new());
    for e in std::fs::read_dir(dir).unwrap().flatten() {
        let path = e.path();
        let name = e.file_name().to_string_lossy().into_owned();
        if path.is_dir()
            && std::fs::read_dir(&path).unwrap().flatten().any(|f| f.path().extension().is_some_and(|x| x == "rs"))
        {
            folders.push(name);
        } else if let Some(stem) = name.strip_suffix(".rs")
            && !matches!(stem, "lib" | "main" | "mod")
        {
            files.push(stem.to_string());
        }
    }
    (files, folders)
}

#[test]
fn the_layout_names_every_folder_and_module_of_the_tree() {
    let root = repo();
    let readme = std::fs::read_to_string(root.join("README.md")).unwrap();
    let entries = layout(&readme, &root);
    assert!(entries.len() > 20, "only {} layout entries parsed", entries.len());
    let listed: BTreeSet<PathBuf> = entries.iter().map(|e| e.path.clone()).collect();
    let mut faults = Vec::new();
    for e in &entries {
        if !root.join(&e.path).exists() {
            faults.push(format!("{} is in the layout but not in the tree", e.path.display()));
            continue;
        }
        let Some(dir) = module_dir(&root, &e.path) else { continue };
        let (files, folders) = modules(&dir);
        for f in files.iter().filter(|f| !e.words.contains(*f)) {
            faults.push(format!("{}: module {f} is not named", e.path.display()));
        }
        let dir = dir.strip_prefix(&root).unwrap().to_path_buf();
        for f in folders {
            // A crate's src/ subfolder is listed under the crate's line; src/cli/ under src/.
            if !listed.contains(&dir.join(&f)) {
                faults.push(format!("{}: folder {f}/ has no line", e.path.display()));
            }
        }
    }
    let manifest = std::fs::read_to_string(root.join("Cargo.toml")).unwrap();
    let members = manifest.split("members = [").nth(1).and_then(|m| m.split(']').next()).unwrap();
    for m in members.split(',').map(|m| m.trim().trim_matches('"')).filter(|m| !m.is_empty() && *m != ".") {
        if !listed.contains(&PathBuf::from(format!("{m}/"))) && !listed.contains(&PathBuf::from(m)) {
            faults.push(format!("workspace member {m} has no line"));
        }
    }
    assert!(faults.is_empty(), "README's Layout and the tree disagree:\n{}", faults.join("\n"));
}

#[test]
fn a_missing_module_or_folder_is_caught() {
    // The check itself: a layout that leaves out a module and names a folder that is not there.
    let readme = "x\n## Layout\n\n```text\ncrates/seg3d-core/    camera, cloud\nnowhere/  nothing\n```\n";
    let root = repo();
    let entries = layout(readme, &root);
    assert_eq!(entries.len(), 2);
    let (files, _) = modules(&module_dir(&root, &entries[0].path).unwrap());
    assert!(files.iter().any(|f| !entries[0].words.contains(f)), "mask is a module the line leaves out");
    assert!(!root.join(&entries[1].path).exists());
}
