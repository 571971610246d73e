//! Print the audit of a model: `cargo run -p kanegen --example audit -- hdv text`.
fn main() {
    let mut args = std::env::args().skip(1);
    let model = args.next().unwrap_or_else(|| "hdv".into());
    let format = args.next().unwrap_or_else(|| "text".into());
    match kanegen::derive_model(&model) {
        Ok(d) => print!(
            "{}",
            kanegen::audit::render(&d, format.parse().unwrap_or(kanegen::audit::Format::Text))
        ),
        Err(e) => {
            eprintln!("error: {e}");
            std::process::exit(1);
        }
    }
}
