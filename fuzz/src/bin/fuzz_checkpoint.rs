//! AFL++ target: the WAM checkpoint loader ([`regen_fuzz::checkpoint`]).

fn main() {
    afl::fuzz!(|data: &[u8]| regen_fuzz::checkpoint(data));
}
