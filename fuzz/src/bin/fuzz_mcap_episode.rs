//! AFL++ target: the episode MCAP reader ([`regen_fuzz::mcap_episode`]).

fn main() {
    afl::fuzz!(|data: &[u8]| regen_fuzz::mcap_episode(data));
}
