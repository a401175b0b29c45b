//! Where a field of a scenario stands in its file (line and column, for messages), and
//! the check every number of a file passes before it is deserialised: finite (except the
//! few figures whose "none" is `inf`) and of a plausible size.

use toml::Value;

/// The figures that may be `inf` ("no cap", "unlimited", "to the end of the run"): the
/// last key of their path.
const MAY_BE_INFINITE: &[&str] = &["rate_msgs_per_s", "range_m", "duration_s", "end_s"];

/// The largest magnitude of any number in a scenario (the physical figures of this
/// simulator are all far below it; beyond it lie typos and attacks).
pub const MAX_MAGNITUDE: f64 = 1e6;

/// The first number of `tree` that is NaN, infinite where it may not be, or larger in
/// magnitude than [`MAX_MAGNITUDE`]: (field path, message).
pub fn bad_number(tree: &toml::Table) -> Option<(String, String)> {
    /// One step of the path to a value: a key or an index (the path is written out only
    /// for the bad number, not for every value on the way: a vehicle loads its scenario
    /// with some 2 000 numbers per 100 UGVs at start-up).
    enum Step<'a> {
        Key(&'a str),
        Index(usize),
    }
    fn written(path: &[Step]) -> String {
        let mut out = String::new();
        for step in path {
            match step {
                Step::Key(k) => {
                    if !out.is_empty() {
                        out.push('.');
                    }
                    out.push_str(k);
                }
                Step::Index(i) => {
                    use std::fmt::Write;
                    let _ = write!(out, "[{i}]");
                }
            }
        }
        out
    }
    fn walk<'a>(v: &'a Value, path: &mut Vec<Step<'a>>, last_key: &str) -> Option<(String, String)> {
        match v {
            Value::Float(x) => {
                let inf_ok = MAY_BE_INFINITE.contains(&last_key) && *x == f64::INFINITY;
                if x.is_nan() || (x.is_infinite() && !inf_ok) || (x.is_finite() && x.abs() > MAX_MAGNITUDE) {
                    let allowed = if MAY_BE_INFINITE.contains(&last_key) {
                        " (or inf)"
                    } else {
                        ""
                    };
                    return Some((
                        written(path),
                        format!("must be a finite number of magnitude at most {MAX_MAGNITUDE:e}{allowed}, got {x}"),
                    ));
                }
                None
            }
            Value::Integer(i) if (*i as f64).abs() > MAX_MAGNITUDE && last_key != "seed" => Some((
                written(path),
                format!("must be at most {MAX_MAGNITUDE:e} in magnitude, got {i}"),
            )),
            Value::Array(a) => a.iter().enumerate().find_map(|(i, x)| {
                path.push(Step::Index(i));
                let bad = walk(x, path, last_key);
                path.pop();
                bad
            }),
            Value::Table(t) => t.iter().find_map(|(k, x)| {
                path.push(Step::Key(k));
                let bad = walk(x, path, k);
                path.pop();
                bad
            }),
            _ => None,
        }
    }
    let mut path = Vec::new();
    tree.iter().find_map(|(k, v)| {
        path.push(Step::Key(k));
        let bad = walk(v, &mut path, k);
        path.pop();
        bad
    })
}

/// The segments of a field path: `faults[0].at_s` → `faults`, 0, `at_s`.
fn segments(field: &str) -> Vec<Result<&str, usize>> {
    let mut out = Vec::new();
    for part in field.split('.') {
        let (key, rest) = part.split_once('[').map_or((part, ""), |(k, r)| (k, r));
        if !key.is_empty() {
            out.push(Ok(key));
        }
        for idx in rest.split('[') {
            if let Some(n) = idx.trim_end_matches(']').parse().ok().filter(|_| !idx.is_empty()) {
                out.push(Err(n));
            }
        }
    }
    out
}

/// A place in a parsed TOML document.
#[derive(Clone, Copy)]
enum Node<'a> {
    Table(&'a toml_edit::Table),
    Item(&'a toml_edit::Item),
    Value(&'a toml_edit::Value),
}

type Span = Option<std::ops::Range<usize>>;

/// The child `seg` of `n`, and the span of its key (or of itself).
fn child<'a>(n: Node<'a>, seg: Result<&str, usize>) -> Option<(Node<'a>, Span)> {
    use toml_edit::Item;
    match (n, seg) {
        (Node::Table(t), Ok(k)) => t.get_key_value(k).map(|(key, it)| (Node::Item(it), key.span())),
        (Node::Table(_), Err(_)) => None,
        (Node::Item(Item::Table(t)), seg) => child(Node::Table(t), seg),
        (Node::Item(Item::Value(v)), seg) => child(Node::Value(v), seg),
        (Node::Item(Item::ArrayOfTables(a)), Err(i)) => a.get(i).map(|t| (Node::Table(t), t.span())),
        (Node::Item(_), _) => None,
        (Node::Value(v), Ok(k)) => v
            .as_inline_table()?
            .get_key_value(k)
            .map(|(key, x)| (Node::Item(x), key.span())),
        (Node::Value(v), Err(i)) => v.as_array()?.get(i).map(|x| (Node::Value(x), x.span())),
    }
}

/// Line and column (1-based) of `field` in the TOML `text`: of the field itself, or of
/// the nearest table above it that the file has (a field left to its default). None when
/// the text does not parse or holds nothing of the path.
pub fn locate(text: &str, field: &str) -> Option<(usize, usize)> {
    let doc = toml_edit::ImDocument::parse(text).ok()?;
    let mut node = Node::Table(doc.as_table());
    let mut span: Span = None;
    for seg in segments(field) {
        let Some((next, s)) = child(node, seg) else { break };
        node = next;
        span = s.or(span);
    }
    let at = span?.start;
    text.get(..at)?;
    Some(line_col(text, at))
}

/// Line and column (1-based, in characters) of byte `at` of `text` (its end if beyond).
pub fn line_col(text: &str, at: usize) -> (usize, usize) {
    let mut at = at.min(text.len());
    while !text.is_char_boundary(at) {
        at -= 1;
    }
    let before = &text[..at];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// The path of the field whose value holds byte `offset` of the TOML `text`
/// (`ugvs[1].heading_deg`, `uav.start_m[2]`): for the message of a type error, which
/// toml gives with its place but without its field. For text that does not parse (a
/// syntax error), the key of the line that holds `offset`, under the last table header
/// above it. None when no key is found.
pub fn field_at(text: &str, offset: usize) -> Option<String> {
    match toml_edit::ImDocument::parse(text) {
        Ok(doc) => {
            let mut path = String::new();
            in_table(doc.as_table(), offset, &mut path).then_some(path)
        }
        Err(_) => field_of_line(text, offset),
    }
}

fn contains(span: Span, offset: usize) -> bool {
    span.is_some_and(|s| s.start <= offset && offset < s.end.max(s.start + 1))
}

fn push_key(path: &mut String, key: &str) {
    if !path.is_empty() {
        path.push('.');
    }
    path.push_str(key);
}

fn in_table(t: &toml_edit::Table, offset: usize, path: &mut String) -> bool {
    use toml_edit::Item;
    for (key, item) in t.iter() {
        let len = path.len();
        push_key(path, key);
        let hit = match item {
            Item::Value(v) => in_value(v, offset, path),
            Item::Table(t) => in_table(t, offset, path),
            Item::ArrayOfTables(a) => a.iter().enumerate().any(|(i, t)| {
                let len = path.len();
                path.push_str(&format!("[{i}]"));
                let hit = in_table(t, offset, path);
                if !hit {
                    path.truncate(len);
                }
                hit
            }),
            Item::None => false,
        };
        if hit {
            return true;
        }
        path.truncate(len);
    }
    false
}

fn in_value(v: &toml_edit::Value, offset: usize, path: &mut String) -> bool {
    if !contains(v.span(), offset) {
        return false;
    }
    if let Some(a) = v.as_array() {
        for (i, x) in a.iter().enumerate() {
            let len = path.len();
            path.push_str(&format!("[{i}]"));
            if in_value(x, offset, path) {
                return true;
            }
            path.truncate(len);
        }
    } else if let Some(t) = v.as_inline_table() {
        for (key, x) in t.iter() {
            let len = path.len();
            push_key(path, key);
            if in_value(x, offset, path) {
                return true;
            }
            path.truncate(len);
        }
    }
    true
}

/// The key of the line holding `offset` under the last header above it, counting the
/// entries of arrays of tables (`[[ugvs]]`) to give their index.
fn field_of_line(text: &str, offset: usize) -> Option<String> {
    let upto = text.get(..offset.min(text.len()))?;
    let line_start = upto.rfind('\n').map_or(0, |k| k + 1);
    let line_end = text[line_start..].find('\n').map_or(text.len(), |k| line_start + k);
    let line = text[line_start..line_end].trim();
    let mut table = String::new();
    let mut counts: std::collections::HashMap<String, usize> = Default::default();
    for l in text[..line_start].lines().map(str::trim) {
        if let Some(name) = l.strip_prefix("[[").and_then(|r| r.split("]]").next()) {
            let name = name.trim().to_string();
            let n = counts.entry(name.clone()).or_insert(0);
            table = format!("{name}[{n}]");
            *n += 1;
        } else if let Some(name) = l.strip_prefix('[').and_then(|r| r.split(']').next()) {
            table = name.trim().to_string();
        }
    }
    let header = |l: &str| {
        l.strip_prefix('[').map(|r| {
            r.trim_start_matches('[')
                .split(']')
                .next()
                .unwrap_or("")
                .trim()
                .to_string()
        })
    };
    if let Some(h) = header(line) {
        return (!h.is_empty()).then_some(h);
    }
    let key = line.split_once('=').map(|(k, _)| k.trim().trim_matches('"'))?;
    if key.is_empty() || key.contains(char::is_whitespace) {
        return None;
    }
    let mut path = table;
    push_key(&mut path, key);
    Some(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    const TEXT: &str = "name = \"x\"\n[radio.ugv_to_ugv]\nloss = 0.5\n\n[[faults]]\nkind = \"kill\"\nat_s = 3.0\n\n[[faults]]\nkind = \"crash\"\nat_s = 4.0\n[uav]\nstart_m = [1.0, nan, 3.0]\n";

    #[test]
    fn the_field_of_a_place_is_its_path() {
        let at = |needle: &str| TEXT.find(needle).unwrap();
        assert_eq!(field_at(TEXT, at("0.5")).as_deref(), Some("radio.ugv_to_ugv.loss"));
        assert_eq!(field_at(TEXT, at("4.0")).as_deref(), Some("faults[1].at_s"));
        assert_eq!(field_at(TEXT, at("\"kill\"")).as_deref(), Some("faults[0].kind"));
        assert_eq!(field_at(TEXT, at("nan")).as_deref(), Some("uav.start_m[1]"));
        let inline = "[uav]\nagent = { gain = \"a\", rate = 2 }\n";
        assert_eq!(
            field_at(inline, inline.find("\"a\"").unwrap()).as_deref(),
            Some("uav.agent.gain")
        );
        // text that does not parse: the key of the line, under its header
        let broken = "[[ugvs]]\nx_m = 1\n[[ugvs]]\nx_m = 1 2\n[time]\nlimit = [\n";
        assert_eq!(
            field_at(broken, broken.find("1 2").unwrap() + 2).as_deref(),
            Some("ugvs[1].x_m")
        );
        assert_eq!(field_at(broken, broken.len() - 2).as_deref(), Some("time.limit"));
        assert_eq!(field_at("[a\n", 2).as_deref(), Some("a"));
        assert_eq!(field_at("x y = 1 1\n", 8), None);
    }

    #[test]
    fn fields_are_found_at_their_line_and_column() {
        assert_eq!(locate(TEXT, "radio.ugv_to_ugv.loss"), Some((3, 1)));
        assert_eq!(locate(TEXT, "faults[1].at_s"), Some((11, 1)));
        assert_eq!(locate(TEXT, "faults[0].kind"), Some((6, 1)));
        assert_eq!(locate(TEXT, "uav.start_m"), Some((13, 1)));
        // a field left to its default: the nearest table the file has
        assert_eq!(
            locate(TEXT, "radio.ugv_to_ugv.delay_s"),
            locate(TEXT, "radio.ugv_to_ugv")
        );
        assert!(locate(TEXT, "radio.ugv_to_ugv").is_some());
        assert_eq!(locate(TEXT, "thresholds.x"), None);
    }

    #[test]
    fn every_number_is_finite_and_plausible() {
        let t: toml::Table = toml::from_str(TEXT).unwrap();
        let (field, msg) = bad_number(&t).unwrap();
        assert_eq!(field, "uav.start_m[1]");
        assert!(msg.contains("NaN") && msg.contains("1e6"), "{msg}");
        let ok: toml::Table =
            toml::from_str("[radio.ugv_to_ugv]\nrange_m = inf\n[[faults]]\nduration_s = inf\n").unwrap();
        assert_eq!(bad_number(&ok), None);
        for (bad, at) in [
            ("x = -inf", "x"),
            ("range_m = -inf", "range_m"),
            ("a = 1e9", "a"),
            ("[t]\nb = inf", "t.b"),
            ("n = 1000000000000", "n"),
            ("[a]\nb = [[1.0, 2.0], [3.0, nan]]", "a.b[1][1]"),
            ("[[faults]]\nat_s = 1.0\n[[faults]]\nat_s = nan", "faults[1].at_s"),
            ("[x]\ny = 1.0\n[x.z]\nw = [0.0, {q = nan}]", "x.z.w[1].q"),
        ] {
            let t: toml::Table = toml::from_str(bad).unwrap();
            assert_eq!(bad_number(&t).map(|(f, _)| f).as_deref(), Some(at), "{bad}");
        }
        let seed: toml::Table = toml::from_str("seed = 123456789012").unwrap();
        assert_eq!(bad_number(&seed), None, "a seed is any u64");
    }
}
