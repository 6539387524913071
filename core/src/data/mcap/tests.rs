//! Tests of the MCAP episode encoding: round trips, validation, and robustness to damage.

use std::collections::BTreeMap;
use std::io::Cursor;

use glam::{Quat, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::scan::scan;
use super::schema::*;
use super::write::write_episode_with;
use crate::data::*;
use crate::error::Error;
use crate::sim::{Pose, SimState};

fn random_image(rng: &mut ChaCha8Rng, side: u32) -> Image {
    let mut img = Image::new(side, side);
    rng.fill(&mut img.data[..]);
    img
}

fn state(rng: &mut ChaCha8Rng, step: u32) -> SimState {
    let pose = |rng: &mut ChaCha8Rng| {
        Pose::new(
            Vec3::new(rng.random(), rng.random(), rng.random()),
            Quat::from_rotation_z(rng.random_range(-3.0..3.0)),
        )
    };
    SimState {
        joints: std::array::from_fn(|_| rng.random_range(-2.0..2.0)),
        gripper: rng.random_range(0.0..850.0),
        objects: vec![("bowl".into(), pose(rng)), ("plate".into(), pose(rng))],
        articulations: vec![("drawer".into(), rng.random())],
        grasped: (step % 2 == 1).then(|| ("bowl".to_string(), pose(rng))),
        step,
    }
}

/// A synthetic episode: `n` steps of random `side`-pixel images, values and states on request.
pub(crate) fn synthetic(n: usize, side: u32, values: bool, states: bool, seed: u64) -> Episode {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let steps = (0..n)
        .map(|i| Step {
            obs: Observation {
                agentview: random_image(&mut rng, side),
                wrist: random_image(&mut rng, side),
                proprio: std::array::from_fn(|_| rng.random_range(-1.0..1.0)),
            },
            action: std::array::from_fn(|_| rng.random_range(-1.0..1.0)),
            value: values.then(|| rng.random()),
            state: states.then(|| state(&mut rng, i as u32)),
        })
        .collect();
    Episode {
        meta: EpisodeMeta {
            instruction: "put the black bowl on the plate".into(),
            suite: "spatial".into(),
            task: 3,
            init_id: Some(17),
            source: Source::Pseudo,
            stage: 2,
            success: true,
            control_hz: 20.0,
            frame_stride: 1,
        },
        init_state: states.then(|| state(&mut rng, 0)),
        steps,
    }
}

fn bytes_with(ep: &Episode, compression: Option<::mcap::Compression>) -> Vec<u8> {
    let mut cursor = Cursor::new(Vec::new());
    write_episode_with(&mut cursor, ep, compression).expect("write");
    cursor.into_inner()
}

fn compressions() -> Vec<Option<::mcap::Compression>> {
    #[cfg(not(target_arch = "wasm32"))]
    return vec![None, Some(::mcap::Compression::Lz4)];
    #[cfg(target_arch = "wasm32")]
    return vec![None];
}

#[test]
fn round_trip_all_variants() {
    for (values, states) in [(false, false), (true, false), (false, true), (true, true)] {
        let ep = synthetic(20, 16, values, states, 7);
        for c in compressions() {
            let back = read_episode(&bytes_with(&ep, c)).expect("read");
            assert_eq!(back, ep, "values={values} states={states} compression={c:?}");
        }
    }
}

#[test]
fn round_trip_64px_default_writer_and_sparse_values() {
    let mut ep = synthetic(20, 64, true, true, 11);
    for (i, step) in ep.steps.iter_mut().enumerate() {
        if i % 3 == 0 {
            step.value = None;
        }
        if i % 4 == 0 {
            step.state = None;
        }
    }
    let bytes = episode_to_bytes(&ep).expect("write");
    assert_eq!(read_episode(&bytes).expect("read"), ep);
    // Zero steps and a non-square camera are fine too.
    let mut empty = synthetic(0, 8, false, false, 1);
    empty.init_state = None;
    assert_eq!(read_episode(&episode_to_bytes(&empty).expect("write")).expect("read"), empty);
}

#[test]
fn round_trip_224px_spans_several_chunks() {
    // 8 steps of two 224x224 frames are ~3 MiB of JSON, over the writer's 1 MiB chunk size.
    let ep = synthetic(8, 224, true, true, 13);
    for c in compressions() {
        let bytes = bytes_with(&ep, c);
        assert!(bytes.len() > 3 << 20);
        assert_eq!(read_episode(&bytes).expect("read"), ep);
    }
    let mut big = synthetic(1, 8, false, false, 1);
    big.steps[0].obs.wrist = Image::new(MAX_IMAGE_SIDE + 1, 1);
    assert!(matches!(episode_to_bytes(&big), Err(Error::Episode(_))));
}

#[test]
fn timestamps_and_sequences() {
    let ep = synthetic(5, 4, true, false, 3);
    let bytes = episode_to_bytes(&ep).expect("write");
    let mut seen = Vec::new();
    scan(&bytes, |ch, info, _| {
        seen.push((ch.topic.clone(), info.sequence, info.log_time));
        Ok(())
    })
    .expect("scan");
    assert!(seen.contains(&(TOPIC_META.to_string(), 0, 0)));
    assert!(seen.contains(&(TOPIC_ACTION.to_string(), 4, 200_000_000)));
    assert!(seen.contains(&(TOPIC_VALUE.to_string(), 1, 50_000_000)));
    assert_eq!(step_time_ns(3, 15.0), 200_000_000);
}

#[test]
fn describe_lists_channels_and_meta() {
    let ep = synthetic(20, 8, true, false, 5);
    let bytes = episode_to_bytes(&ep).expect("write");
    let s = describe(&bytes).expect("describe");
    let topics: Vec<&str> = s.channels.iter().map(|c| c.topic.as_str()).collect();
    assert_eq!(topics, [TOPIC_META, TOPIC_AGENTVIEW, TOPIC_WRIST, TOPIC_PROPRIO, TOPIC_ACTION, TOPIC_VALUE]);
    assert_eq!(s.message_count, 1 + 20 * 5);
    assert_eq!(s.channels[1].schema_name, SCHEMA_RAW_IMAGE);
    assert_eq!(s.channels[1].message_count, 20);
    assert!((s.duration_s - 0.95).abs() < 1e-9);
    assert_eq!(s.num_steps, Some(20));
    assert_eq!(s.meta.as_ref(), Some(&ep.meta));
    let text = s.to_string();
    assert!(text.contains("/camera/wrist") && text.contains("put the black bowl"), "{text}");
    let json = serde_json::to_string(&s).expect("json");
    assert_eq!(serde_json::from_str::<McapSummary>(&json).expect("parse"), s);
}

#[test]
fn schemas_are_json() {
    for (topic, name, schema, _) in CHANNELS {
        let v: serde_json::Value = serde_json::from_str(schema).unwrap_or_else(|e| panic!("{topic}: {e}"));
        assert_eq!(v["title"], name, "{topic}");
    }
}

/// Re-writes `bytes` through `mcap::Writer`, letting `edit` change (topic, schema name) or drop
/// a channel.
fn rewrite(bytes: &[u8], edit: impl Fn(&str, &str) -> Option<(String, String)>) -> Vec<u8> {
    rewrite_filtered(bytes, edit, |_, _| true)
}

/// [`rewrite`] that also drops the messages for which `keep(topic, sequence)` is false.
fn rewrite_filtered(
    bytes: &[u8],
    edit: impl Fn(&str, &str) -> Option<(String, String)>,
    keep: impl Fn(&str, u32) -> bool,
) -> Vec<u8> {
    let mut msgs = Vec::new();
    let channels = scan(bytes, |ch, info, data| {
        if keep(&ch.topic, info.sequence) {
            msgs.push((ch.id, info, data.to_vec()));
        }
        Ok(())
    })
    .expect("scan");
    let mut w = ::mcap::Writer::new(Cursor::new(Vec::new())).expect("writer");
    let mut ids = BTreeMap::new();
    for ch in &channels {
        let schema = ch.schema.as_ref().expect("schema");
        if let Some((topic, name)) = edit(&ch.topic, &schema.name) {
            let sid = w.add_schema(&name, &schema.encoding, &schema.data).expect("schema");
            let cid = w.add_channel(sid, &topic, &ch.message_encoding, &BTreeMap::new()).expect("channel");
            ids.insert(ch.id, cid);
        }
    }
    for (id, info, data) in msgs {
        if let Some(&channel_id) = ids.get(&id) {
            let header = ::mcap::records::MessageHeader {
                channel_id,
                sequence: info.sequence,
                log_time: info.log_time,
                publish_time: info.log_time,
            };
            w.write_to_known_channel(&header, &data).expect("message");
        }
    }
    w.finish().expect("finish");
    w.into_inner().into_inner()
}

fn expect_episode_err(bytes: &[u8], needle: &str) {
    match read_episode(bytes) {
        Err(Error::Episode(msg)) => assert!(msg.contains(needle), "{msg:?} lacks {needle:?}"),
        other => panic!("expected an episode error containing {needle:?}, got {other:?}"),
    }
}

#[test]
fn rewrite_unchanged_reads_back() {
    let ep = synthetic(6, 8, true, true, 2);
    let same = rewrite(&episode_to_bytes(&ep).expect("write"), |t, n| Some((t.into(), n.into())));
    assert_eq!(read_episode(&same).expect("read"), ep);
}

#[test]
fn unknown_schema_on_required_channel_fails() {
    let bytes = episode_to_bytes(&synthetic(6, 8, false, false, 2)).expect("write");
    for topic in [TOPIC_AGENTVIEW, TOPIC_ACTION, TOPIC_META] {
        let bad = rewrite(&bytes, |t, n| {
            Some((t.into(), if t == topic { "foxglove.CompressedImage".into() } else { n.into() }))
        });
        expect_episode_err(&bad, topic);
    }
}

#[test]
fn missing_channel_fails() {
    let bytes = episode_to_bytes(&synthetic(6, 8, true, false, 2)).expect("write");
    for topic in [TOPIC_WRIST, TOPIC_PROPRIO, TOPIC_META] {
        let bad = rewrite(&bytes, |t, n| (t != topic).then(|| (t.into(), n.into())));
        expect_episode_err(&bad, topic);
    }
    // The optional /value channel may go; extra channels are ignored.
    let no_value = rewrite(&bytes, |t, n| (t != TOPIC_VALUE).then(|| (t.into(), n.into())));
    let ep = read_episode(&no_value).expect("read");
    assert!(ep.steps.iter().all(|s| s.value.is_none()));
    let renamed =
        rewrite(&bytes, |t, n| Some((if t == TOPIC_VALUE { "/extra".into() } else { t.into() }, n.into())));
    assert!(read_episode(&renamed).is_ok());
}

#[test]
fn inconsistent_step_counts_fail() {
    let mut ep = synthetic(6, 8, false, false, 2);
    let bytes = episode_to_bytes(&ep).expect("write");
    let same = |t: &str, n: &str| Some((t.to_string(), n.to_string()));
    let bad = rewrite_filtered(&bytes, same, |t, seq| !(t == TOPIC_ACTION && seq == 3));
    expect_episode_err(&bad, "/action has 5 messages but the episode has 6 steps");
    let bad = rewrite_filtered(&bytes, same, |t, seq| !(t == TOPIC_WRIST && seq == 5));
    expect_episode_err(&bad, "/camera/wrist has 5 messages");
    let bad = rewrite_filtered(&bytes, same, |t, _| t != TOPIC_META);
    expect_episode_err(&bad, "/episode/meta has no message");
    // The writer refuses what it cannot represent.
    ep.steps[2].obs.wrist.data.pop();
    assert!(matches!(episode_to_bytes(&ep), Err(Error::Episode(_))));
    let mut ep = synthetic(3, 8, false, false, 2);
    ep.meta.control_hz = 0.0;
    assert!(matches!(episode_to_bytes(&ep), Err(Error::Episode(_))));
    let mut ep = synthetic(3, 8, false, false, 2);
    ep.steps[1].action[0] = f32::NAN;
    assert!(matches!(episode_to_bytes(&ep), Err(Error::Episode(_))));
}

#[test]
fn not_mcap_fails() {
    for bytes in [&b""[..], b"hello world, not an mcap file at all", &[0x89, b'M', b'C', b'A']] {
        assert!(matches!(read_episode(bytes), Err(Error::Mcap(_))));
        assert!(matches!(describe(bytes), Err(Error::Mcap(_))));
    }
}

#[test]
fn truncated_files_fail_without_panic() {
    for c in compressions() {
        let bytes = bytes_with(&synthetic(8, 8, true, true, 9), c);
        let len = bytes.len();
        let cuts = (0..len.min(400)).chain((0..len).step_by(7)).chain(len.saturating_sub(400)..len);
        for cut in cuts {
            let r = read_episode(&bytes[..cut]);
            assert!(r.is_err(), "cut at {cut} of {len} read fine");
            assert!(describe(&bytes[..cut]).is_err(), "describe of cut at {cut}");
            if let Err(e) = r {
                assert!(!e.to_string().contains('\n'), "multi-line error {e}");
            }
        }
    }
}

#[test]
fn corrupted_bytes_never_panic() {
    let mut rng = ChaCha8Rng::seed_from_u64(42);
    for c in compressions() {
        let bytes = bytes_with(&synthetic(6, 8, true, true, 4), c);
        let mut ok = 0;
        for trial in 0..3000 {
            let mut bad = bytes.clone();
            let flips = 1 + trial % 4;
            for _ in 0..flips {
                let at = rng.random_range(0..bad.len());
                bad[at] = if trial % 3 == 0 { rng.random() } else { bad[at] ^ (1 << rng.random_range(0..8)) };
            }
            ok += usize::from(read_episode(&bad).is_ok());
            let _ = describe(&bad);
        }
        // CRCs catch nearly every flip; the few that pass land in ignored bytes.
        assert!(ok < 300, "{ok} corrupted files read fine");
    }
}

#[test]
fn absurd_sizes_are_rejected() {
    let bytes = episode_to_bytes(&synthetic(2, 4, false, false, 2)).expect("write");
    // A huge image claimed in a JSON body, via a rewritten message.
    let mut msgs = Vec::new();
    let channels = scan(&bytes, |ch, info, data| {
        msgs.push((ch.topic.clone(), info, data.to_vec()));
        Ok(())
    })
    .expect("scan");
    let mut w = ::mcap::Writer::new(Cursor::new(Vec::new())).expect("writer");
    let mut ids = BTreeMap::new();
    for ch in &channels {
        let s = ch.schema.as_ref().expect("schema");
        let sid = w.add_schema(&s.name, &s.encoding, &s.data).expect("schema");
        ids.insert(ch.topic.clone(), w.add_channel(sid, &ch.topic, "json", &BTreeMap::new()).expect("ch"));
    }
    for (topic, info, data) in msgs {
        let data = if topic == TOPIC_AGENTVIEW {
            let mut v: serde_json::Value = serde_json::from_slice(&data).expect("json");
            v["width"] = serde_json::json!(4_000_000_000u32);
            v["step"] = serde_json::json!(3_000_000_000u32);
            serde_json::to_vec(&v).expect("json")
        } else if topic == TOPIC_META {
            let mut v: serde_json::Value = serde_json::from_slice(&data).expect("json");
            v["num_steps"] = serde_json::json!(u32::MAX);
            serde_json::to_vec(&v).expect("json")
        } else {
            data
        };
        let header = ::mcap::records::MessageHeader {
            channel_id: ids[&topic],
            sequence: info.sequence,
            log_time: info.log_time,
            publish_time: info.log_time,
        };
        w.write_to_known_channel(&header, &data).expect("message");
    }
    w.finish().expect("finish");
    let bad = w.into_inner().into_inner();
    expect_episode_err(&bad, TOPIC_AGENTVIEW);
}
