//! `covey replay FILE --frame T --png OUT`: a frame of the recorded scene drawn from the
//! `foxglove.SceneUpdate` messages alone. A lockstep paper-consensus run is recorded; its last
//! frame is a PNG of the stated size with the robots' colour where the run's last step put the
//! robots (trajectory.csv) and not where they started; a time past the end, a time that is not
//! one, a file that is not a recording and a recording without its scene are refused in one line.
//! `--display-hz` sets how many scenes a recording holds.

use covey_tests::{assert_refused, covey, stdout, Covey, Scratch};
use std::path::Path;

/// The PNG's width, height and RGB pixels.
fn read_png(path: &Path) -> (u32, u32, Vec<u8>) {
    let decoder = png::Decoder::new(std::fs::File::open(path).expect("the PNG exists"));
    let mut reader = decoder.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("a frame");
    assert_eq!(info.color_type, png::ColorType::Rgb, "an RGB picture");
    buf.truncate(info.buffer_size());
    (info.width, info.height, buf)
}

/// `pixel (col, row) = ((x - X0) * S, (Y1 - y) * S)` as printed by `covey replay --frame`.
fn view(out: &str) -> (f64, f64, f64) {
    let line = out.lines().find(|l| l.contains("pixel (col, row)")).expect("the view line");
    let nums: Vec<f64> = line
        .split(|c: char| !(c.is_ascii_digit() || c == '.' || c == '-' || c == 'e'))
        .filter_map(|t| t.parse().ok())
        .collect();
    // "W x H px; pixel (col, row) = ((x - X0) * S, (Y1 - y) * S)": X0, Y1, S
    let n = nums.len();
    assert!(n >= 6 && nums[n - 3] == nums[n - 1], "{line}");
    (nums[n - 4], nums[n - 2], nums[n - 3])
}

/// Each robot's (x, y) at trajectory.csv's last step.
fn positions_at(out: &Path, last: bool) -> Vec<(f64, f64)> {
    let text = std::fs::read_to_string(out.join("trajectory.csv")).expect("trajectory.csv");
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap_or_else(|| panic!("no column {n}"));
    let (step, robot, x, y) = (col("step"), col("robot"), col("x"), col("y"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    let steps = rows.iter().map(|r| r[step].parse::<u64>().unwrap());
    let want = if last { steps.max().unwrap() } else { 0 };
    let mut at: Vec<(usize, (f64, f64))> = rows
        .iter()
        .filter(|r| r[step].parse::<u64>().unwrap() == want)
        .map(|r| (r[robot].parse().unwrap(), (r[x].parse().unwrap(), r[y].parse().unwrap())))
        .collect();
    at.sort_by_key(|(i, _)| *i);
    at.into_iter().map(|(_, p)| p).collect()
}

fn red(px: &[u8]) -> bool {
    px[0] > 150 && px[1] < 120 && px[2] < 100
}

#[test]
fn a_recorded_scene_is_drawn_where_it_puts_the_robots() {
    let dir = Scratch::new("scene-frame");
    let out = dir.join("run");
    let file = dir.join("run.mcap");
    // 100 steps of dt = 0.01: the last step (100) has a scene (every 5th step).
    Covey::run("paper-consensus", &out).duration(1.0).flag("record", file.display()).succeeds(dir.path());
    let png = dir.join("frame.png");
    let (w, h) = (640u32, 480u32);
    let args = ["replay", &file.display().to_string(), "--frame", "end", "--png", &png.display().to_string()];
    let o = covey(&[&args[..], &["--size", "640x480"]].concat(), dir.path());
    assert!(o.status.success(), "replay --frame: {}", covey_tests::stderr(&o));
    let text = stdout(&o);
    assert!(text.contains("5 entities"), "region, cells, edges, robots, gaussians: {text}");
    let (x0, y1, s) = view(&text);
    let (pw, ph, pixels) = read_png(&png);
    assert_eq!((pw, ph), (w, h), "the stated size");
    let at = |(x, y): (f64, f64)| {
        let (c, r) = (((x - x0) * s).round() as i64, ((y1 - y) * s).round() as i64);
        assert!(
            (0..i64::from(w)).contains(&c) && (0..i64::from(h)).contains(&r),
            "({x}, {y}) is off the picture"
        );
        let i = 3 * (r as usize * w as usize + c as usize);
        &pixels[i..i + 3]
    };
    let end = positions_at(&out, true);
    assert_eq!(end.len(), 20);
    for (i, p) in end.iter().enumerate() {
        assert!(red(at(*p)), "robot {i} at {p:?}: pixel {:?} is not the robots' red", at(*p));
    }
    // Where a robot started, far from where any robot ended: no robot is drawn there.
    let radius = 0.014 * 3.0; // the scene's robot spheres are 0.02 x Q's diameter across
    let start = positions_at(&out, false);
    let empty: Vec<_> = start
        .iter()
        .filter(|p| end.iter().all(|q| ((p.0 - q.0).powi(2) + (p.1 - q.1).powi(2)).sqrt() > radius))
        .collect();
    assert!(!empty.is_empty(), "some robot moved away from where it started");
    for p in empty {
        assert!(!red(at(*p)), "a robot is drawn at the start position {p:?}, where no robot ended");
    }
    assert_eq!(&pixels[..3], &[255, 255, 255], "the corner is background");

    // Refusals, each one line.
    let f = file.display().to_string();
    let o = covey(&["replay", &f, "--frame", "1000", "--png", "x.png"], dir.path());
    assert_refused("a time past the end", &o, "past its end");
    let o = covey(&["replay", &f, "--frame", "soon", "--png", "x.png"], dir.path());
    assert_refused("a time that is not one", &o, "--frame");
    let o = covey(&["replay", &f, "--frame", "end", "--png", "x.jpg"], dir.path());
    assert_refused("not a PNG name", &o, ".png");
    std::fs::write(dir.join("notes.txt"), "not a recording").unwrap();
    let o = covey(&["replay", "notes.txt", "--frame", "end", "--png", "x.png"], dir.path());
    assert_refused("not a recording", &o, "notes.txt");
    let bare = dir.join("no-scene.mcap");
    copy_without(&file, &bare, "/covey/scene");
    let o = covey(&["replay", &bare.display().to_string(), "--frame", "end", "--png", "x.png"], dir.path());
    assert_refused("a recording without its scene", &o, "has no /covey/scene channel");
    assert!(!dir.join("x.png").exists(), "nothing drawn for a refusal");
}

/// The recording `from` again at `to`, its metadata and every message but those on `topic`.
fn copy_without(from: &Path, to: &Path, topic: &str) {
    let buf = std::fs::read(from).unwrap();
    let out = std::io::BufWriter::new(std::fs::File::create(to).unwrap());
    let mut w = mcap::Writer::new(out).unwrap();
    for rec in mcap::read::LinearReader::new(&buf).unwrap() {
        if let mcap::records::Record::Metadata(m) = rec.unwrap() {
            w.write_metadata(&m).unwrap();
        }
    }
    for m in mcap::MessageStream::new(&buf).unwrap() {
        let m = m.unwrap();
        if m.channel.topic != topic {
            w.write(&m).unwrap();
        }
    }
    w.finish().unwrap();
}

/// Messages on `topic` in the MCAP file's summary.
fn count(file: &Path, topic: &str) -> u64 {
    let buf = std::fs::read(file).unwrap();
    let summary = mcap::Summary::read(&buf).unwrap().expect("a summary");
    let stats = summary.stats.expect("statistics");
    let ids: Vec<u16> = summary.channels.values().filter(|c| c.topic == topic).map(|c| c.id).collect();
    ids.iter().map(|id| stats.channel_message_counts.get(id).copied().unwrap_or(0)).sum()
}

#[test]
fn the_display_rate_sets_how_often_the_scene_is_recorded() {
    let dir = Scratch::new("display-hz");
    // 1 s of dt = 0.01: at 5 Hz a scene every 20th step (0, 20, ..., 100), at the default every 5th.
    for (hz, scenes) in [(Some("5"), 6), (None, 21)] {
        let file = dir.join(&format!("sim-{}.mcap", hz.unwrap_or("default")));
        let mut c =
            Covey::simulate("paper-consensus", &dir.join("sim")).duration(1.0).flag("record", file.display());
        if let Some(hz) = hz {
            c = c.flag("display-hz", hz);
        }
        c.succeeds(dir.path());
        assert_eq!(count(&file, "/covey/scene"), scenes, "--display-hz {hz:?}");
        assert_eq!(count(&file, "/covey/robot/0/state"), 101, "the states do not depend on it");
    }
    let sim = ["simulate", "--preset", "paper-consensus", "--duration", "0.1"];
    let o = covey(&[&sim[..], &["--record", "x.mcap", "--display-hz", "0"]].concat(), dir.path());
    assert_refused("a display rate of 0", &o, "--display-hz");
    let o = covey(&[&sim[..], &["--display-hz", "5"]].concat(), dir.path());
    assert_refused("a display rate with nothing to record", &o, "--display-hz needs --record");
}
