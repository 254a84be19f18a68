//! `--apply`: a model (or structure) file written again with fitted
//! effects added as `[[effects]]` tables, its file references rewritten
//! for the new location (what `rths diagnose` writes, in either domain).

use std::path::{Component, Path, PathBuf};

use anyhow::Result;
use rths_app::error::bad_input;

/// `target` written relative to directory `base` (both absolute).
fn relative(target: &Path, base: &Path) -> PathBuf {
    let t: Vec<Component> = target.components().collect();
    let b: Vec<Component> = base.components().collect();
    let common = t.iter().zip(&b).take_while(|(x, y)| x == y).count();
    let mut out = PathBuf::new();
    for _ in common..b.len() {
        out.push("..");
    }
    for c in &t[common..] {
        out.push(c);
    }
    out
}

fn absolute(p: &Path) -> PathBuf {
    std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf())
}

/// The model file's text with `effects` appended as `[[effects]]` tables
/// (replacing the model's own when `replace`) and its file references
/// rewritten for the new location.
pub fn applied_model_text(
    model_path: &Path,
    out: &Path,
    effects: &[rths_models::effects::Effect],
    replace: bool,
    note: &str,
) -> Result<String> {
    let text = std::fs::read_to_string(model_path)
        .map_err(|e| bad_input(format!("{}: cannot read: {e}", model_path.display())))?;
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .map_err(|e| bad_input(format!("{}: {e}", model_path.display())))?;
    let from = absolute(model_path.parent().unwrap_or(Path::new(".")));
    let to = absolute(out.parent().unwrap_or(Path::new(".")));
    let rebase = |v: &str| -> Option<String> {
        let p = Path::new(v);
        if p.is_absolute() || rths_models::ground_motion::known(v).is_some() {
            return None;
        }
        Some(relative(&from.join(p), &to).display().to_string())
    };
    if let Some(f) = doc
        .get("structure")
        .and_then(|s| s.get("file"))
        .and_then(|f| f.as_str())
        .and_then(rebase)
    {
        doc["structure"]["file"] = toml_edit::value(f);
    }
    if let Some(r) = doc
        .get("ground_motion")
        .and_then(|s| s.get("record"))
        .and_then(|f| f.as_str())
        .and_then(rebase)
    {
        doc["ground_motion"]["record"] = toml_edit::value(r);
    }
    if replace {
        doc.remove("effects");
    }
    #[derive(serde::Serialize)]
    struct List<'a> {
        effects: &'a [rths_models::effects::Effect],
    }
    let table = toml::to_string(&List { effects })?;
    let mut s = doc.to_string();
    if !s.ends_with('\n') {
        s.push('\n');
    }
    s.push_str(&format!("\n# {note}\n{table}"));
    Ok(s)
}
