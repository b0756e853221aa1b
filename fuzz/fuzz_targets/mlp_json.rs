#![no_main]
//! Fuzz target `mlp_json`: see [`lasesom_fuzz::check_mlp_json`] for what it checks.

libfuzzer_sys::fuzz_target!(|data: &[u8]| lasesom_fuzz::check_mlp_json(data));
