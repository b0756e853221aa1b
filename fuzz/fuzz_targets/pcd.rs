#![no_main]
//! Fuzz target `pcd`: see [`lasesom_fuzz::check_pcd`] for what it checks.

libfuzzer_sys::fuzz_target!(|data: &[u8]| lasesom_fuzz::check_pcd(data));
