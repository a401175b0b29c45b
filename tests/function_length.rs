//! Functions with one job each: no non-test function of the workspace's Rust sources
//! (crates/, bin/, examples/) is longer than [`MAX_LINES`] lines, outside the bench's
//! report writer. Functions are found by parsing (syn), not by pattern: every free
//! function, method and trait method with a body, except those under `#[cfg(test)]` or
//! `#[test]`.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use syn::visit::Visit;

const MAX_LINES: usize = 120;

/// The bench's report writer: a table of figures, written as one.
const ALLOWED: &[(&str, &str)] = &[("crates/swarm-bench/src/report.rs", "markdown")];

fn is_test(attrs: &[syn::Attribute]) -> bool {
    attrs.iter().any(|a| {
        a.path().is_ident("test")
            || (a.path().is_ident("cfg")
                && a.meta
                    .require_list()
                    .is_ok_and(|l| l.tokens.to_string().contains("test")))
    })
}

/// Every function with a body: (name, lines).
#[derive(Default)]
struct Functions(Vec<(String, usize)>);

impl Functions {
    /// A function's lines: from its `fn` to the end of its body (not its doc comment).
    fn add(&mut self, sig: &syn::Signature, body: &syn::Block) {
        let (from, to) = (sig.fn_token.span.start().line, body.brace_token.span.close().end().line);
        self.0.push((sig.ident.to_string(), to - from + 1));
    }
}

impl<'ast> Visit<'ast> for Functions {
    fn visit_item_mod(&mut self, m: &'ast syn::ItemMod) {
        if !is_test(&m.attrs) {
            syn::visit::visit_item_mod(self, m);
        }
    }
    fn visit_item_impl(&mut self, i: &'ast syn::ItemImpl) {
        if !is_test(&i.attrs) {
            syn::visit::visit_item_impl(self, i);
        }
    }
    fn visit_item_fn(&mut self, f: &'ast syn::ItemFn) {
        if !is_test(&f.attrs) {
            self.add(&f.sig, &f.block);
            syn::visit::visit_item_fn(self, f);
        }
    }
    fn visit_impl_item_fn(&mut self, f: &'ast syn::ImplItemFn) {
        if !is_test(&f.attrs) {
            self.add(&f.sig, &f.block);
            syn::visit::visit_impl_item_fn(self, f);
        }
    }
    fn visit_trait_item_fn(&mut self, f: &'ast syn::TraitItemFn) {
        if let (Some(body), false) = (&f.default, is_test(&f.attrs)) {
            self.add(&f.sig, body);
        }
        syn::visit::visit_trait_item_fn(self, f);
    }
}

fn sources(dir: &Path, out: &mut Vec<PathBuf>) {
    for e in std::fs::read_dir(dir).into_iter().flatten().flatten() {
        let p = e.path();
        let name = e.file_name();
        if p.is_dir() {
            // a crate's own tests/ are tests
            if name != "tests" && name != "target" {
                sources(&p, out);
            }
        } else if p.extension().is_some_and(|x| x == "rs") {
            out.push(p);
        }
    }
}

/// The functions over the limit: (file relative to the repository, name) → lines.
fn long_functions() -> BTreeMap<(String, String), usize> {
    let repo = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let mut files = Vec::new();
    for d in ["crates", "bin", "examples"] {
        sources(&repo.join(d), &mut files);
    }
    assert!(files.len() > 50, "found only {} sources", files.len());
    let mut long = BTreeMap::new();
    for f in files {
        let text = std::fs::read_to_string(&f).unwrap();
        let ast = syn::parse_file(&text).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        let mut v = Functions::default();
        v.visit_file(&ast);
        let rel = f.strip_prefix(&repo).unwrap().display().to_string();
        for (name, lines) in v.0 {
            if lines > MAX_LINES {
                long.insert((rel.clone(), name), lines);
            }
        }
    }
    long
}

#[test]
fn no_function_is_over_120_lines_but_the_bench_report() {
    let long = long_functions();
    for (file, name) in ALLOWED {
        assert!(
            long.contains_key(&(file.to_string(), name.to_string())),
            "{file}: {name} is no longer over {MAX_LINES} lines: take it off ALLOWED"
        );
    }
    let mut new = Vec::new();
    for ((file, name), lines) in &long {
        let key = (file.as_str(), name.as_str());
        if !ALLOWED.contains(&key) {
            new.push(format!("{file}: {name} has {lines} lines"));
        }
    }
    assert!(new.is_empty(), "functions over {MAX_LINES} lines: {new:#?}");
    println!("over {MAX_LINES} lines: {long:#?}");
}

#[test]
fn the_finder_sees_a_long_function_and_skips_tests() {
    let body = "    let x = 1;\n".repeat(130);
    let text = format!(
        "/// A doc comment\n/// of two lines.\nfn long() {{\n{body}}}\nfn short() {{}}\n#[cfg(test)]\nmod tests {{\n    fn in_tests() {{\n{body}    }}\n}}\nstruct S;\nimpl S {{\n    fn method(&self) {{\n{body}    }}\n}}\n#[test]\nfn a_test() {{\n{body}}}\n"
    );
    let mut v = Functions::default();
    v.visit_file(&syn::parse_file(&text).unwrap());
    let got: Vec<(&str, usize)> = v.0.iter().map(|(n, l)| (n.as_str(), *l)).collect();
    assert_eq!(got, [("long", 132), ("short", 1), ("method", 132)]);
}
