//! The page's run logic, natively: seeds, block-wise imagination, grounding, the MCAP download.
//! Uses the shipped `models/object_base` and the software renderer (lavapipe).

use regen_core::data::{Source, read_episode};
use regen_core::regen::{FeedbackLoop, SeededFrom, generate};
use regen_core::render::Renderer;
use regen_core::suites::Suite;
use regen_core::wam::{CHUNK, CandleWam};
use regen_web::session::{RunSettings, SeedKind, Session, Stop, build_seed, grounded_rgb, imagined_rgb};

fn model() -> CandleWam {
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../models/object_base");
    let weights = std::fs::read(format!("{root}.safetensors")).unwrap();
    let json = std::fs::read_to_string(format!("{root}.json")).unwrap();
    CandleWam::from_bytes(&weights, &json).unwrap()
}

fn renderer() -> Renderer {
    pollster::block_on(Renderer::new(64)).expect("a renderer (lavapipe: .ci/setup)")
}

#[test]
fn a_regen_run_streams_blocks_grounds_from_the_seed_and_exports_mcap() {
    let model = model();
    let mut r = renderer();
    let defaults = RunSettings::defaults(Suite::Object);
    assert_eq!(defaults.feedback, FeedbackLoop::Chunk, "the page runs regen generate's default loop");
    let settings = RunSettings { t_max: 40, feedback: FeedbackLoop::Paper, ..defaults };
    assert_eq!((settings.task, settings.current), (0, 6), "replay task 0 seeded by the first new task");
    let seed = pollster::block_on(build_seed(&settings, &mut r)).unwrap();
    assert_eq!(seed.frames.len(), CHUNK);
    assert_eq!(seed.origin.task, 6, "ReGen seeds show the current task");

    let mut s = Session::new(&model, settings.clone(), seed.clone()).unwrap();
    let mut blocks = 0;
    while s.step_block(&model).unwrap() {
        blocks += 1;
        assert!(s.trajectory().len() <= blocks * CHUNK);
        assert_eq!(s.stop().is_some(), s.is_done());
    }
    assert!(blocks >= 2 && blocks <= 40usize.div_ceil(CHUNK), "{blocks} blocks");
    let tr = s.trajectory().clone();
    assert!(tr.len() > CHUNK && tr.len() <= 40, "{} steps", tr.len());
    assert!(s.values().iter().all(|v| (0.0..=1.0).contains(v)));
    assert_eq!(s.stop(), Some(if tr.stopped_by_value { Stop::Value } else { Stop::Tmax }));
    for t in 0..CHUNK {
        assert_eq!(tr.steps[t].obs, seed.frames[t], "step {t} is fed the seed frame");
    }
    // The page's run is regen_core's generation of that one chain.
    let chains = regen_core::regen::plan_chains(
        Suite::Object,
        &[0],
        1,
        std::slice::from_ref(&seed),
        regen_core::regen::SeedPolicy::Shared,
    )
    .unwrap();
    let whole =
        generate(&model, &settings.generate_config(), std::slice::from_ref(&seed), &chains, &mut |_| {})
            .unwrap();
    assert_eq!(whole[0], tr);

    let rgb = imagined_rgb(&tr, 3, 5);
    assert_eq!(rgb.len(), 2 * 2 * 64 * 64 * 3, "two steps, two cameras");
    assert_eq!(&rgb[..64 * 64 * 3], &tr.steps[3].obs.agentview.data[..]);
    assert!(imagined_rgb(&tr, 50, 60).is_empty(), "past the end: nothing");

    let g = pollster::block_on(s.ground(&mut r)).unwrap();
    assert_eq!(g.frames.len(), tr.len());
    let rgb = grounded_rgb(&g, 0, 1);
    assert_eq!(rgb.len(), 2 * 64 * 64 * 3, "one step, two cameras");
    assert_eq!(&rgb[..64 * 64 * 3], &seed.frames[0].agentview.data[..], "grounded frame 0 is the seed's");
    assert!(grounded_rgb(&g, 5, 2).is_empty());
    assert!(g.first_frame_is_seed, "the grounded run starts from the seed's state");
    assert_eq!(g.psnr_per_step[0], 100.0);
    assert_eq!(g.seeded_from, SeededFrom::Seed);
    assert!(!g.same_scene, "an Object seed of task 6 lacks task 0's objects");
    assert_eq!(g.success_step, None, "so task 0's goal cannot hold");
    assert!(g.imagined_psnr().is_some_and(|p| p > 5.0 && p < 100.0));

    let ep = read_episode(&s.episode_mcap().unwrap()).unwrap();
    assert_eq!(ep.meta.source, Source::Pseudo);
    assert_eq!((ep.meta.task, ep.steps.len()), (0, tr.len()));
    assert_eq!(ep.steps[0].obs, seed.frames[0]);
    assert_eq!(ep.steps.iter().map(|st| st.value.unwrap()).collect::<Vec<_>>(), s.values());
}

#[test]
fn a_chunk_run_queries_once_per_block_and_compares_only_the_blocks_frames() {
    let model = model();
    let mut r = renderer();
    let settings = RunSettings { t_max: 40, ..RunSettings::defaults(Suite::Goal) };
    let seed = pollster::block_on(build_seed(&settings, &mut r)).unwrap();
    let mut s = Session::new(&model, settings.clone(), seed.clone()).unwrap();
    while s.step_block(&model).unwrap() {}
    let tr = s.trajectory().clone();
    assert_eq!(tr.frame_stride, CHUNK);
    // Two blocks and the terminal step fit in 40 steps, unless the value rule stopped after one.
    assert!(tr.len() == 2 * CHUNK + 1 || (tr.len() == CHUNK + 1 && tr.stopped_by_value), "{}", tr.len());
    assert_eq!(tr.steps[0].obs, seed.frames[0]);
    assert!(
        tr.steps[..CHUNK].iter().all(|st| st.obs == seed.frames[0]),
        "block 0 holds the seed's first frame"
    );
    let g = pollster::block_on(s.ground(&mut r)).unwrap();
    assert_eq!(g.frames.len(), tr.len());
    let late: Vec<f32> = (CHUNK..tr.len()).step_by(CHUNK).map(|t| g.psnr_per_step[t]).collect();
    let mean = late.iter().sum::<f32>() / late.len() as f32;
    assert_eq!(g.imagined_psnr(), Some(mean), "the PSNR of the imagined frames alone");
    let ep = read_episode(&s.episode_mcap().unwrap()).unwrap();
    assert_eq!(ep.meta.frame_stride, CHUNK as u32);
}

#[test]
fn a_dagger_run_grounds_in_the_previous_tasks_own_scene() {
    let model = model();
    let mut r = renderer();
    let settings = RunSettings {
        seed: SeedKind::Dagger,
        task: 2,
        init: 3,
        t_max: 20,
        ..RunSettings::defaults(Suite::Object)
    };
    let seed = pollster::block_on(build_seed(&settings, &mut r)).unwrap();
    assert_eq!(seed.origin.task, 2);
    assert!(seed.frames.iter().all(|f| *f == seed.frames[0]), "a still scene");
    let mut s = Session::new(&model, settings, seed).unwrap();
    while s.step_block(&model).unwrap() {}
    let g = pollster::block_on(s.ground(&mut r)).unwrap();
    assert!(g.same_scene && g.first_frame_is_seed);
    assert_eq!(g.frames.len(), s.trajectory().len());
}

#[test]
fn bad_settings_are_one_line_errors() {
    let ok = RunSettings::defaults(Suite::Goal);
    assert!(ok.validate().is_ok());
    for (bad, needle) in [
        (RunSettings { task: 10, ..ok.clone() }, "task 10"),
        (RunSettings { current: 99, ..ok.clone() }, "current task 99"),
        (RunSettings { init: 50, ..ok.clone() }, "init index 50"),
        (RunSettings { t_max: 0, ..ok.clone() }, "t_max"),
        (RunSettings { t_max: 16, ..ok.clone() }, "t_max > 16"),
        (RunSettings { temperature: f32::NAN, ..ok.clone() }, "temperature"),
    ] {
        let e = bad.validate().unwrap_err().to_string();
        assert!(e.contains(needle) && !e.contains('\n'), "{e}");
    }
    let json = r#"{"suite":"object","task":0,"current":6,"seed":"regen","init":0,"t_max":48,"temperature":1.0,"flow_steps":5,"noise_seed":0,"extra":1}"#;
    assert!(serde_json::from_str::<RunSettings>(json).is_err(), "unknown fields are refused");
}
