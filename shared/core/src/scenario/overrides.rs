//! `--set KEY=VALUE`: dotted paths (`followers[1].l`) edited into the TOML table before the
//! scenario is parsed.

/// Looks up a serde_path_to_error path (`a.b[1].c`) in a TOML table, for error messages.
pub(super) fn lookup<'a>(table: &'a toml::Table, path: &str) -> Option<&'a toml::Value> {
    let mut cur: Option<&toml::Value> = None;
    for seg in split_path(path).ok()? {
        cur = match (cur, seg) {
            (None, Seg::Key(k)) => table.get(&k),
            (Some(toml::Value::Table(t)), Seg::Key(k)) => t.get(&k),
            (Some(toml::Value::Array(a)), Seg::Index(i)) => a.get(i),
            _ => None,
        };
        cur?;
    }
    cur
}

enum Seg {
    Key(String),
    Index(usize),
}

/// Splits `a.b[1].c` (or `a.b.1.c`) into segments.
fn split_path(path: &str) -> Result<Vec<Seg>, String> {
    let mut out = Vec::new();
    for part in path.split('.') {
        let (name, mut rest) = match part.find('[') {
            Some(i) => (&part[..i], &part[i..]),
            None => (part, ""),
        };
        if name.is_empty() && rest.is_empty() {
            return Err(format!("empty segment in key path `{path}`"));
        }
        if !name.is_empty() {
            match name.parse::<usize>() {
                Ok(i) if !out.is_empty() => out.push(Seg::Index(i)),
                _ => out.push(Seg::Key(name.to_string())),
            }
        }
        while let Some(r) = rest.strip_prefix('[') {
            let end = r.find(']').ok_or_else(|| format!("unclosed `[` in key path `{path}`"))?;
            let idx =
                r[..end].parse::<usize>().map_err(|_| format!("bad index `{}` in key path `{path}`", &r[..end]))?;
            out.push(Seg::Index(idx));
            rest = &r[end + 1..];
        }
        if !rest.is_empty() {
            return Err(format!("unexpected `{rest}` in key path `{path}`"));
        }
    }
    Ok(out)
}

/// Applies one `KEY=VALUE` override. VALUE is read as a TOML value (`5`, `0.5`, `true`,
/// `[1, 2, 3]`, `"paper"`), or else taken as a string (`safety.mode=paper`).
pub fn apply_override(table: &mut toml::Table, spec: &str) -> Result<(), String> {
    let (key, raw) = spec.split_once('=').ok_or_else(|| format!("`{spec}` is not KEY=VALUE"))?;
    let key = key.trim();
    let raw = raw.trim();
    let value = match format!("v = {raw}").parse::<toml::Table>() {
        Ok(mut t) => t.remove("v").unwrap_or(toml::Value::String(raw.to_string())),
        Err(_) => toml::Value::String(raw.to_string()),
    };
    let segs = split_path(key)?;
    let Some((last, init)) = segs.split_last() else {
        return Err(format!("empty key in `{spec}`"));
    };
    let mut root = toml::Value::Table(std::mem::take(table));
    let result = set_in(&mut root, key, init, last, value);
    if let toml::Value::Table(t) = root {
        *table = t;
    }
    result
}

fn set_in(root: &mut toml::Value, key: &str, init: &[Seg], last: &Seg, value: toml::Value) -> Result<(), String> {
    let mut cur = root;
    for seg in init {
        cur = match (cur, seg) {
            (toml::Value::Table(t), Seg::Key(k)) => {
                t.entry(k.clone()).or_insert_with(|| toml::Value::Table(toml::Table::new()))
            }
            (toml::Value::Array(a), Seg::Index(i)) => {
                let n = a.len();
                a.get_mut(*i).ok_or_else(|| format!("{key}: index {i} is out of range (the list has {n} entries)"))?
            }
            (v, _) => return Err(format!("{key}: cannot descend into a {}", v.type_str())),
        };
    }
    match (cur, last) {
        (toml::Value::Table(t), Seg::Key(k)) => {
            t.insert(k.clone(), value);
        }
        (toml::Value::Array(a), Seg::Index(i)) => {
            let n = a.len();
            *a.get_mut(*i).ok_or_else(|| format!("{key}: index {i} is out of range (the list has {n} entries)"))? =
                value;
        }
        (v, _) => return Err(format!("{key}: cannot set a field inside a {}", v.type_str())),
    }
    Ok(())
}
