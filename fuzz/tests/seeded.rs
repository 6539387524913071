//! The fuzz targets on their seeds and on seeded mutations of them: no panic, and the seeds
//! themselves read (so the corpus the fuzzer starts from is valid). `REGEN_FUZZ_CASES` sets the
//! number of mutated inputs per target (default 3000), `REGEN_FUZZ_SEED` the seed. Crashes the
//! coverage-guided runs found are kept as regression inputs below.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

fn cases() -> usize {
    std::env::var("REGEN_FUZZ_CASES").ok().and_then(|v| v.parse().ok()).unwrap_or(3000)
}

fn rng(salt: u64) -> ChaCha8Rng {
    let seed = std::env::var("REGEN_FUZZ_SEED").ok().and_then(|v| v.parse().ok()).unwrap_or(0xf022_u64);
    ChaCha8Rng::seed_from_u64(seed ^ salt)
}

fn corpus(target: &str) -> Vec<Vec<u8>> {
    regen_fuzz::seeds().into_iter().filter(|s| s.0 == target).map(|s| s.2).collect()
}

#[test]
fn seeds_are_valid_inputs() {
    for bytes in corpus("mcap_episode") {
        assert!(regen_core::data::read_episode(&bytes).is_ok());
    }
    let (json, weights) = regen_fuzz::tiny_checkpoint();
    assert!(regen_core::wam::CandleWam::from_bytes(&weights, &json).is_ok());
}

#[test]
fn mcap_reader_survives_mutations() {
    let seeds = corpus("mcap_episode");
    let mut r = rng(1);
    let t0 = std::time::Instant::now();
    for i in 0..cases() {
        regen_fuzz::mcap_episode(&regen_fuzz::mutate(&mut r, &seeds[i % seeds.len()]));
    }
    eprintln!("mcap_episode: {} mutated inputs in {:.1} s", cases(), t0.elapsed().as_secs_f64());
}

#[test]
fn checkpoint_loader_survives_mutations() {
    let seeds = corpus("checkpoint");
    let mut r = rng(2);
    let t0 = std::time::Instant::now();
    let n = cases() / 10; // a load builds a model: slower per input
    for i in 0..n {
        regen_fuzz::checkpoint(&regen_fuzz::mutate(&mut r, &seeds[i % seeds.len()]));
    }
    eprintln!("checkpoint: {n} mutated inputs in {:.1} s", t0.elapsed().as_secs_f64());
}

/// Inputs on which a coverage-guided run crashed a target; each must now be an error or a value.
#[test]
fn crashes_found_by_afl_stay_fixed() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/crashes");
    let mut files: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().path()).collect();
    files.sort();
    assert!(!files.is_empty());
    for path in files {
        let bytes = std::fs::read(&path).unwrap();
        let name = path.file_name().unwrap().to_string_lossy().to_string();
        let target =
            if name.starts_with("mcap_episode") { regen_fuzz::mcap_episode } else { regen_fuzz::checkpoint };
        let r = std::panic::catch_unwind(|| target(&bytes));
        assert!(r.is_ok(), "{name} panics");
        if name.starts_with("mcap_episode") {
            assert!(regen_core::data::read_episode(&bytes).is_err(), "{name} is corrupt");
        }
    }
}
