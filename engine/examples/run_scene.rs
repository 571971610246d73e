//! Load a scene file, simulate it, read named columns, write the CSV.
//! `cargo run -p kanegen-engine --example run_scene -- SCENE.toml OUT.csv`
use kanegen_engine::{Scene, run};

fn main() {
    if let Err(e) = simulate_and_write() {
        eprintln!("error: {e}");
        std::process::exit(1);
    }
}

fn simulate_and_write() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let scene_file = args
        .next()
        .unwrap_or("examples/scenes/lateral-translation.toml".into());
    let scene = Scene::load(scene_file.as_ref())?; // located errors: file:line:col
    let history = run(&scene, &|_t| {})?; // every output, by name
    let tip_u2 = history
        .column("tip_u2")
        .ok_or("the model has no output tip_u2")?;
    let peak = tip_u2.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    println!(
        "{}: peak |tip_u2| = {peak:.4} m, {} steps",
        scene.file, history.work.steps
    );
    if let Some(out) = args.next() {
        let file = std::fs::File::create(out)?;
        history.write_csv(file, &scene.solve.outputs)?; // t,tip_u1,tip_u2,tip_u3
    }
    Ok(())
}
