//! Writes the seed corpora to `DIR/<target>/` (default `fuzz/in`).

fn main() -> std::io::Result<()> {
    let root = std::path::PathBuf::from(std::env::args().nth(1).unwrap_or_else(|| "fuzz/in".into()));
    for (target, name, bytes) in regen_fuzz::seeds() {
        let dir = root.join(target);
        std::fs::create_dir_all(&dir)?;
        std::fs::write(dir.join(&name), &bytes)?;
        println!("{}/{name}: {} bytes", dir.display(), bytes.len());
    }
    Ok(())
}
