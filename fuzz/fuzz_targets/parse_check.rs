//! Bytes -> description text -> `parse_str` -> `check`, rendering every
//! diagnostic: no input may panic, hang or exhaust memory.
#![no_main]

use libfuzzer_sys::fuzz_target;

/// Inputs longer than this are skipped (the parser is linear; longer inputs
/// only slow the search down).
const MAX_LEN: usize = 64 * 1024;

fuzz_target!(|data: &[u8]| {
    if data.len() > MAX_LEN {
        return;
    }
    let src = String::from_utf8_lossy(data);
    match kanegen::parse::parse_str(&src, "fuzz.kane") {
        Ok(model) => {
            if let Err(d) =
                kanegen::check::check(&model, &kanegen_runtime::modes::family_max_derivative)
            {
                let _ = d.with_source("fuzz.kane", &*src).to_string();
            }
        }
        Err(d) => {
            let _ = d.to_string();
        }
    }
});
