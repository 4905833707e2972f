//! Keeps `PROTOCOL.md` in step with the code: parses its layout tables, its service tables and its
//! type-name and size lines, and compares every number with the compiled `offset_of!`,
//! `size_of`, `align_of`, field types, iceoryx2 type names and service settings.

use iceoryx2::prelude::ZeroCopySend;

use crate::services::{self, EventSettings, PubSubSettings};
use crate::{Command, ControllerHello, PlantDescriptor, PlantOutput, Telemetry};

const DOC: &str = include_str!("../PROTOCOL.md");

/// One field as compiled: name, offset, size, Rust type name.
type Compiled = (&'static str, usize, usize, &'static str);

fn size_of_field<T, F>(_: impl Fn(&T) -> &F) -> usize {
    size_of::<F>()
}

fn type_of_field<T, F>(_: impl Fn(&T) -> &F) -> &'static str {
    core::any::type_name::<F>()
}

/// The compiled layout of `$t`, field by field in declaration order.
macro_rules! compiled {
    ($t:ty { $($f:ident),* $(,)? }) => {
        vec![$((
            stringify!($f),
            core::mem::offset_of!($t, $f),
            size_of_field(|s: &$t| &s.$f),
            type_of_field(|s: &$t| &s.$f),
        )),*]
    };
}

/// The text from the line `heading` to the next heading of the same or a higher level.
fn section(heading: &str) -> &'static str {
    let start = DOC
        .find(&format!("\n{heading}\n"))
        .unwrap_or_else(|| panic!("PROTOCOL.md has no heading {heading:?}"))
        + 1;
    let level = heading.split(' ').next().unwrap_or("###");
    let body = &DOC[start + heading.len()..];
    let end = body
        .match_indices("\n#")
        .find(|(i, _)| {
            let line = &body[i + 1..];
            let hashes = line.bytes().take_while(|&b| b == b'#').count();
            hashes <= level.len()
        })
        .map(|(i, _)| i)
        .unwrap_or(body.len());
    &body[..end]
}

/// The data rows of the tables in `text` (rows whose first cell starts with a backtick), as
/// trimmed cells without backticks.
fn rows(text: &str) -> Vec<Vec<String>> {
    text.lines()
        .filter(|l| l.starts_with("| `"))
        .map(|l| {
            l.trim()
                .trim_matches('|')
                .split('|')
                .map(|c| c.trim().replace('`', ""))
                .collect()
        })
        .collect()
}

fn number(cell: &str, what: &str) -> usize {
    cell.parse()
        .unwrap_or_else(|_| panic!("{what}: {cell:?} is not a number"))
}

fn check_payload<T: ZeroCopySend>(name: &str, compiled: Vec<Compiled>) {
    let text = section(&format!("### `{name}`"));

    // SAFETY: type_name only returns the string given to #[type_name]; no layout is assumed.
    let type_name = unsafe { <T as ZeroCopySend>::type_name() };
    assert!(
        text.contains(&format!("- iceoryx2 type name: `{type_name}`\n")),
        "{name}: PROTOCOL.md must state the type name `{type_name}`"
    );
    let size_line = format!(
        "- size: {} bytes, alignment: {}\n",
        size_of::<T>(),
        align_of::<T>()
    );
    assert!(
        text.contains(&size_line),
        "{name}: PROTOCOL.md must say {size_line:?}"
    );

    let doc_rows = rows(text);
    let doc_names: Vec<&str> = doc_rows.iter().map(|r| r[0].as_str()).collect();
    let code_names: Vec<&str> = compiled.iter().map(|c| c.0).collect();
    assert_eq!(doc_names, code_names, "{name}: fields differ");
    for (row, (field, offset, size, ty)) in doc_rows.iter().zip(&compiled) {
        assert_eq!(
            row.len(),
            6,
            "{name}.{field}: expected 6 columns, got {row:?}"
        );
        assert_eq!(row[1], *ty, "{name}.{field}: type");
        assert_eq!(number(&row[2], field), *offset, "{name}.{field}: offset");
        assert_eq!(number(&row[3], field), *size, "{name}.{field}: size");
    }
    // The listed fields cover the whole struct: no implicit padding, no unlisted field.
    let total: usize = compiled.iter().map(|c| c.2).sum();
    assert_eq!(
        total,
        size_of::<T>(),
        "{name}: fields do not cover the struct"
    );
    let mut end = 0;
    for (field, offset, size, _) in &compiled {
        assert_eq!(*offset, end, "{name}.{field}: padding before it");
        end = offset + size;
    }
}

#[test]
fn payload_tables_match_the_compiled_layouts() {
    check_payload::<PlantDescriptor>(
        "PlantDescriptor",
        compiled!(PlantDescriptor {
            protocol_version,
            flags,
            run_id,
            period_ns,
            command_budget_ns,
            n_outputs,
            n_inputs,
            n_states,
            watchdog_ticks,
            state_orders,
            plant_name,
            signal_names,
            safe_rule,
            safe_ramp_ticks,
            reserved,
        }),
    );
    check_payload::<ControllerHello>(
        "ControllerHello",
        compiled!(ControllerHello {
            protocol_version,
            status,
            run_id,
            controller_id,
            period_ns,
            n_outputs,
            n_inputs,
            mismatch,
            flags,
            reserved,
        }),
    );
    check_payload::<PlantOutput>(
        "PlantOutput",
        compiled!(PlantOutput {
            run_id,
            seq,
            t_plant_s,
            t_pub_ns,
            deadline_ns,
            n_outputs,
            flags,
            y,
            applied_seq,
            episode_start,
            n_inputs,
            applied_kind,
            applied_v,
        }),
    );
    check_payload::<Command>(
        "Command",
        compiled!(Command {
            run_id,
            seq,
            t_recv_ns,
            t_pub_ns,
            compute_ns,
            n_inputs,
            flags,
            v,
        }),
    );
    check_payload::<Telemetry>(
        "Telemetry",
        compiled!(Telemetry {
            run_id,
            seq,
            t_plant_s,
            n_states,
            n_inputs,
            flags,
            reserved,
            x,
            v,
            u,
        }),
    );
}

#[test]
fn service_tables_match_the_settings() {
    let pubsub: [(&str, &str, PubSubSettings); 5] = [
        ("descriptor", "PlantDescriptor", services::DESCRIPTOR),
        ("hello", "ControllerHello", services::HELLO),
        ("plant-output", "PlantOutput", services::PLANT_OUTPUT),
        ("command", "Command", services::COMMAND),
        ("telemetry", "Telemetry", services::TELEMETRY),
    ];
    let doc = rows(section("### Publish-subscribe services"));
    assert_eq!(doc.len(), pubsub.len(), "publish-subscribe table rows");
    for (row, (what, payload, s)) in doc.iter().zip(pubsub) {
        assert_eq!(row[0], format!("fuzzloop/<loop>/{what}"));
        assert_eq!(row[1], payload, "{what}: payload");
        let n = |i: usize| number(&row[i], what);
        assert_eq!(n(4), s.history_size, "{what}: history");
        assert_eq!(n(5), s.subscriber_max_buffer_size, "{what}: buffer");
        assert_eq!(n(6), s.max_publishers, "{what}: max publishers");
        assert_eq!(n(7), s.max_subscribers, "{what}: max subscribers");
        assert_eq!(n(8), s.max_nodes, "{what}: max nodes");
        assert!(s.enable_safe_overflow);
    }
    assert!(DOC.contains("`enable_safe_overflow = true`"));

    let events: [(&str, EventSettings); 2] = [
        ("plant-output-event", services::PLANT_OUTPUT_EVENT),
        ("command-event", services::COMMAND_EVENT),
    ];
    let doc = rows(section("### Event services (optional, for blocking waits)"));
    assert_eq!(doc.len(), events.len(), "event table rows");
    for (row, (what, s)) in doc.iter().zip(events) {
        assert_eq!(row[0], format!("fuzzloop/<loop>/{what}"));
        let n = |i: usize| number(&row[i], what);
        assert_eq!(n(2), s.max_notifiers, "{what}: max notifiers");
        assert_eq!(n(3), s.max_listeners, "{what}: max listeners");
        assert_eq!(n(4), s.max_nodes, "{what}: max nodes");
        assert_eq!(n(5), s.event_id_max_value, "{what}: event id max");
    }
    assert!(DOC.contains(&format!(
        "`EVENT_SAMPLE_PUBLISHED = {}`",
        services::EVENT_SAMPLE_PUBLISHED
    )));
    assert!(DOC.contains(&format!(
        "`DESCRIPTOR_RESEND_PERIOD_MS = {}`",
        services::DESCRIPTOR_RESEND_PERIOD_MS
    )));
}

#[test]
fn the_domain_defaults_match() {
    let text = section("### iceoryx2 domain: prefix and root path");
    let prefix = format!(
        "`{}<uid>{}`",
        services::IOX_PREFIX_HEAD,
        services::IOX_PREFIX_TAIL
    );
    let root = format!(
        "`{}<uid>{}`",
        services::IOX_ROOT_HEAD,
        services::IOX_ROOT_TAIL
    );
    assert!(text.contains(&prefix), "PROTOCOL.md §2 must name {prefix}");
    assert!(text.contains(&root), "PROTOCOL.md §2 must name {root}");
    // Its example for root (uid 0) is what the code makes.
    let example = format!(
        "(root:\n  `{}`, `{}`)",
        services::default_iox_prefix(0),
        services::default_iox_root(0)
    );
    assert!(
        text.contains(&example),
        "PROTOCOL.md §2 must say {example:?}"
    );
}

#[test]
fn constants_and_flags_match() {
    use crate::controller_to_plant::*;
    use crate::handshake::*;
    use crate::plant_to_controller::*;
    use crate::plant_to_recorder::*;
    assert!(DOC.starts_with(&format!(
        "# fuzzloop wire protocol, version {}\n",
        crate::PROTOCOL_VERSION
    )));
    assert!(DOC.contains(&format!(
        "`MAX_OUTPUTS = {}`, `MAX_INPUTS = {}`, `MAX_STATES = {}`",
        crate::MAX_OUTPUTS,
        crate::MAX_INPUTS,
        crate::MAX_STATES
    )));
    // The flag values the tables name.
    let row = |payload: &str, field: &str| -> String {
        rows(section(&format!("### `{payload}`")))
            .into_iter()
            .find(|r| r[0] == field)
            .map(|r| r[5].clone())
            .unwrap_or_else(|| panic!("{payload}.{field} missing"))
    };
    let has = |text: &str, v: u32, what: &str| {
        assert!(
            text.contains(&format!("{v} {what}")),
            "{text:?} lacks {v} {what}"
        )
    };
    let f = row("PlantDescriptor", "flags");
    has(&f, DESCRIPTOR_FLAG_TELEMETRY, "publishes telemetry");
    has(&f, DESCRIPTOR_FLAG_LOCKSTEP, "lockstep");
    let f = row("PlantOutput", "flags");
    has(&f, OUTPUT_FLAG_LOCKSTEP, "lockstep");
    has(&f, OUTPUT_FLAG_SAFE_STATE, "plant in safe state");
    has(&f, OUTPUT_FLAG_LAST, "last sample");
    let f = row("PlantOutput", "applied_kind");
    has(&f, APPLIED_NONE, "none");
    has(&f, APPLIED_NEW, "new");
    has(&f, APPLIED_HELD, "held");
    has(&f, APPLIED_SAFE, "safe");
    let f = row("PlantDescriptor", "safe_rule");
    has(&f, SAFE_RULE_ZERO, "zero");
    has(&f, SAFE_RULE_RAMP, "ramp");
    assert!(DOC.contains("`NO_SEQ = u64::MAX`") && NO_SEQ == u64::MAX);
    assert!(DOC.contains("`NO_TICK = u64::MAX`") && NO_TICK == u64::MAX);
    let f = row("Command", "flags");
    has(&f, COMMAND_FLAG_FROZEN, "adaptation frozen");
    has(&f, COMMAND_FLAG_LAST, "last command");
    let f = row("Telemetry", "flags");
    has(&f, TELEMETRY_FLAG_HELD, "command late");
    has(&f, TELEMETRY_FLAG_SAFE, "safe command");
    let f = row("ControllerHello", "status");
    has(&f, HELLO_ACCEPTED, "accepted");
    has(&f, HELLO_REFUSED, "refused");
    assert!(DOC.contains(&format!(
        "`mismatch` bits: `{MISMATCH_VERSION}` protocol version, `{MISMATCH_OUTPUTS}` outputs, \
         `{MISMATCH_INPUTS}` inputs, `{MISMATCH_PERIOD}` period, `{MISMATCH_INVALID}` invalid descriptor."
    )));
}

#[test]
fn the_parser_fails_on_a_wrong_table() {
    // A guard against a test that cannot fail: the parser sees the rows it checks.
    let text = section("### `PlantOutput`");
    let r = rows(text);
    assert_eq!(r.len(), 13);
    assert_eq!(
        r[7],
        ["y", "[f64; 8]", "48", "64", "plant unit", "y_1..y_n"]
    );
    let wrong = std::panic::catch_unwind(|| {
        check_payload::<PlantOutput>(
            "PlantOutput",
            compiled!(PlantOutput {
                run_id,
                seq,
                t_pub_ns,
                t_plant_s,
                deadline_ns,
                n_outputs,
                flags,
                y,
                applied_seq,
                episode_start,
                n_inputs,
                applied_kind,
                applied_v,
            }),
        )
    });
    assert!(wrong.is_err(), "swapped fields must be detected");
}

#[test]
fn the_zenoh_key_expressions_name_the_services_and_carry_the_payloads_bytes() {
    let text = section("## 10. Over zenoh");
    let keys = rows(&text[text.find("### Key expressions").expect("key table")..]);
    let samples: [(&str, &str, usize); 5] = [
        ("plant-output", "PlantOutput", size_of::<PlantOutput>()),
        ("command", "Command", size_of::<Command>()),
        ("telemetry", "Telemetry", size_of::<Telemetry>()),
        (
            "descriptor",
            "PlantDescriptor",
            size_of::<PlantDescriptor>(),
        ),
        ("hello", "ControllerHello", size_of::<ControllerHello>()),
    ];
    for (what, payload, size) in samples {
        let key = format!("fuzzloop/<loop>/{what}");
        let row = keys
            .iter()
            .find(|r| r[0] == key)
            .unwrap_or_else(|| panic!("no row for {key}"));
        assert_eq!(row[2], payload, "{key}: payload");
        assert_eq!(number(&row[3], what), size, "{key}: bytes");
        // The same name as the iceoryx2 service (section 2).
        assert_eq!(services::service_name_string("<loop>", what), key);
    }
    for clock in ["clock/ping", "clock/pong"] {
        let row = keys
            .iter()
            .find(|r| r[0] == format!("fuzzloop/<loop>/{clock}"))
            .unwrap_or_else(|| panic!("no row for {clock}"));
        assert_eq!(number(&row[3], clock), 24, "{clock}: three u64");
    }
    assert_eq!(keys.len(), 7, "the key expression table's rows");
}
