//! The controller node's cache warm-up (`predict` evaluates `Controller::law_command` once after
//! its sleep, before the sample arrives) changes nothing: a closed loop whose controller is warmed
//! up before every step gives bit-for-bit the same commands and estimates as one that is not, for
//! all three built-in examples (both discretizations).

use fuzzloop_controller::config::{ControllerSection, ReferenceSection, build_params};
use fuzzloop_law::Controller;
use fuzzloop_plant::config::{PlantSection, build_plant};
use fuzzloop_rt::config::ConfigFile;

/// v and x̂ of every tick of a 2 s closed loop; `warm` warms the controller up before each step
/// with the previous y at the tick's time, as the node does.
fn run(example: u8, warm: bool) -> Vec<f64> {
    let (_, text) = fuzzloop_rt::builtin::example(example).unwrap();
    let file: ConfigFile<ControllerSection, ReferenceSection, PlantSection> =
        ConfigFile::from_toml(text).unwrap();
    let params = build_params(&file.controller, &file.reference).unwrap();
    let period = 1e-3;
    let mut c = Controller::new(&params, period).unwrap();
    let mut p = build_plant(&file.plant).unwrap();
    let n = c.n();
    let (mut y, mut v, mut u) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let (mut last_y, mut wv, mut wg) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let mut out = Vec::new();
    for k in 0..2_000 {
        let t = k as f64 * period;
        if warm {
            c.law_command(t, &last_y, &mut wv, &mut wg);
        }
        p.output(&mut y);
        out.extend_from_slice(c.xhat());
        c.step(t, &y, &mut v).unwrap();
        out.extend_from_slice(&v);
        p.advance(t, period, &v, &mut u);
        last_y.copy_from_slice(&y);
    }
    out
}

#[test]
fn warming_up_changes_no_bit() {
    for example in 1..=3 {
        let cold = run(example, false);
        let warm = run(example, true);
        assert!(cold.iter().all(|x| x.is_finite()), "example {example}");
        assert_eq!(
            cold.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            warm.iter().map(|x| x.to_bits()).collect::<Vec<_>>(),
            "example {example}"
        );
    }
}
