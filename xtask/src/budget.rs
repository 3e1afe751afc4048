//! The committed flash / RAM / stack budget of the image (`hil/m4/budget.toml`), RTIC-style:
//! the build fails when the image outgrows it.

use std::path::Path;

use anyhow::{bail, Context, Result};
use serde::Deserialize;

/// Upper bounds in bytes.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct Budget {
    /// Flash: `.vector_table` + `.text` + `.rodata` + `.data`'s load image.
    pub flash_bytes: u64,
    /// Static RAM: `.data` + `.bss` + `.uninit`.
    pub ram_bytes: u64,
    /// Stack high-water mark, measured by painting.
    pub stack_bytes: u64,
}

/// Measured figures to hold against a [`Budget`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Measured {
    /// Flash bytes.
    pub flash: u64,
    /// Static RAM bytes.
    pub ram: u64,
    /// Stack high-water bytes.
    pub stack: u64,
}

/// Read the budget file.
pub fn load(path: &Path) -> Result<Budget> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read the image budget {}", path.display()))?;
    toml::from_str(&text).with_context(|| format!("{} is not a valid budget file", path.display()))
}

/// `Ok` when every figure is within its bound; otherwise an error listing each excess.
pub fn check(budget: &Budget, measured: &Measured, path: &Path) -> Result<()> {
    let rows = [
        ("flash", measured.flash, budget.flash_bytes),
        ("static RAM", measured.ram, budget.ram_bytes),
        ("stack high-water", measured.stack, budget.stack_bytes),
    ];
    let over: Vec<String> = rows
        .iter()
        .filter(|(_, got, limit)| got > limit)
        .map(|(what, got, limit)| format!("{what} {got} B > budget {limit} B"))
        .collect();
    if !over.is_empty() {
        bail!(
            "the image outgrew {}: {}; shrink it, or raise the budget in a commit that says why",
            path.display(),
            over.join(", ")
        );
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const BUDGET: Budget = Budget {
        flash_bytes: 1000,
        ram_bytes: 200,
        stack_bytes: 300,
    };

    #[test]
    fn within_and_at_the_bounds_passes() {
        let at = Measured {
            flash: 1000,
            ram: 200,
            stack: 300,
        };
        assert!(check(&BUDGET, &at, Path::new("b.toml")).is_ok());
    }

    #[test]
    fn each_excess_is_named() {
        let over = Measured {
            flash: 1001,
            ram: 200,
            stack: 301,
        };
        let err = check(&BUDGET, &over, Path::new("b.toml"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("flash 1001 B > budget 1000 B"), "{err}");
        assert!(
            err.contains("stack high-water 301 B > budget 300 B"),
            "{err}"
        );
        assert!(!err.contains("static RAM"), "{err}");
    }

    #[test]
    fn parses_the_committed_format_and_refuses_unknown_keys() {
        let ok: Budget =
            toml::from_str("flash_bytes = 1\nram_bytes = 2\nstack_bytes = 3\n").unwrap();
        assert_eq!(
            ok,
            Budget {
                flash_bytes: 1,
                ram_bytes: 2,
                stack_bytes: 3
            }
        );
        assert!(toml::from_str::<Budget>(
            "flash_bytes = 1\nram_bytes = 2\nstack_bytes = 3\nx = 4\n"
        )
        .is_err());
    }
}
