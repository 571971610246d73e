//! Bytes -> description text -> `parse_str` + `check`, and for a valid
//! description the whole derivation (`derive_source`: symbolic engine and
//! linearization). No input may panic, hang or exhaust memory.
#![no_main]

use libfuzzer_sys::fuzz_target;

/// Inputs longer than this are skipped: a valid description of this size
/// already derives a large model, and the engine's cost grows with it.
const MAX_LEN: usize = 4 * 1024;

fuzz_target!(|data: &[u8]| {
    if data.len() > MAX_LEN {
        return;
    }
    let src = String::from_utf8_lossy(data);
    let Ok(model) = kanegen::parse::parse_str(&src, "fuzz.kane") else {
        return;
    };
    if kanegen::check::check(&model, &kanegen_runtime::modes::family_max_derivative).is_err() {
        return;
    }
    match kanegen::derive_source(&src, "fuzz.kane") {
        Ok(d) => {
            let _ = d.system.equations.len();
        }
        Err(e) => {
            let _ = e.to_string();
        }
    }
});
