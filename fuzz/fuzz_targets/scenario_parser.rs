//! Bytes → text → `Scenario::from_toml` → `validate`: nothing may panic, and a scenario
//! that parses and validates survives a TOML round trip unchanged and still valid (the
//! supervisor writes it back as `scenario.toml`, the medium re-validates it).
#![no_main]

use libfuzzer_sys::fuzz_target;
use shared::scenario::Scenario;

fuzz_target!(|data: &[u8]| {
    // Invalid UTF-8 is refused by the file reader before the parser sees it; give the
    // parser the lossy text so those inputs still exercise it.
    let text = String::from_utf8_lossy(data);
    let Ok(s) = Scenario::from_toml(&text) else {
        return;
    };
    if s.validate().is_err() {
        return;
    }
    let back = toml::to_string(&s).expect("an accepted scenario serialises to TOML");
    let again = Scenario::from_toml(&back).expect("its TOML parses back");
    assert_eq!(again, s, "round trip changed the scenario:\n{back}");
    again.validate().expect("and it is still valid");
});
