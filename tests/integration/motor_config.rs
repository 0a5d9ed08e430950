//! `[motor]` in a configuration file: every key is read, and a bad value names its file, line, key,
//! what was found and what was expected.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use orchard_nav::config::Config;
use orchard_nav::motor::keya::{Channel, HeartbeatLayout, SpeedEncoding};
use orchard_nav::motor::{DriverKind, MirroredSide, Transport};
use std::path::Path;

fn load(text: &str) -> Result<Config, String> {
    Config::from_toml(text, Path::new("vehicle.toml")).map_err(|e| e.to_string())
}

#[test]
fn a_zlac_on_rs485_with_its_own_timings_is_read() {
    let c = load(
        "[motor]\ndriver = \"zlac8015d\"\nport = \"/dev/ttyUSB1\"\nnode_id = 3\nleft_channel = \"B\"\n\
         mirrored_side = \"left\"\nsend_period_ms = 100\nreply_timeout_ms = 30\n\
         [motor.zlac8015d]\noffline_timeout_ms = 400\n[motor.safety]\ncomm_loss_timeout_ms = 500\n",
    )
    .unwrap();
    let m = c.motor;
    assert_eq!(
        (m.driver, m.node_id, m.left_channel, m.mirrored_side),
        (DriverKind::Zlac8015d, 3, Channel::B, MirroredSide::Left)
    );
    assert_eq!((m.send_period_ms, m.reply_timeout_ms, m.zlac8015d.offline_timeout_ms), (100, 30, 400));
    assert_eq!(m.safety.comm_loss_timeout_ms, 500);
}

#[test]
fn an_older_keya_on_socketcan_is_read() {
    let c = load(
        "[motor]\ntransport = \"socketcan\"\ncan_interface = \"can1\"\ncan_bitrate_kbps = 250\n\
         [motor.keya]\nspeed_encoding = \"word_swapped\"\nspeed_full_scale = 1000\nheartbeat_layout = \"single\"\n",
    )
    .unwrap();
    let m = c.motor;
    assert_eq!((m.transport, m.can_interface.as_str(), m.can_bitrate_kbps), (Transport::Socketcan, "can1", 250));
    assert_eq!(
        (m.keya.speed_encoding, m.keya.speed_full_scale, m.keya.heartbeat_layout),
        (SpeedEncoding::WordSwapped, 1000, HeartbeatLayout::Single)
    );
}

#[test]
fn bad_motor_values_are_located_and_explained() {
    let cases = [
        (
            "[motor]\nsend_period_ms = 900\n",
            "vehicle.toml:2:18: `motor.send_period_ms`: found 900, expected an integer in 10..=250 (a quarter of the KEYA's 1000 ms watchdog)",
        ),
        (
            "[motor]\ndriver = \"zlac8015d\"\ntransport = \"socketcan\"\n",
            "vehicle.toml:3:13: `motor.transport`: found \"socketcan\", expected \"slcan\"",
        ),
        (
            "[motor]\ncan_bitrate_kbps = 300\n",
            "vehicle.toml:2:20: `motor.can_bitrate_kbps`: found 300, expected one of 10, 20",
        ),
        (
            "[motor]\nnode_id = 0\n",
            "vehicle.toml:2:11: `motor.node_id`: found 0, expected a CAN node address in 1..=127",
        ),
        (
            "[motor]\nleft_channel = \"C\"\n",
            "vehicle.toml:2:16: `motor.left_channel`: unknown variant `C`, expected `A` or `B`",
        ),
        (
            "[motor.keya]\nspeed_encoding = \"big\"\n",
            "vehicle.toml:2:18: `motor.keya.speed_encoding`: unknown variant `big`, expected one of `be32`, `word_swapped`, `le32`",
        ),
        (
            "[motor.safety]\ncomm_loss_timeout_ms = 60\n",
            "vehicle.toml:2:24: `motor.safety.comm_loss_timeout_ms`: found 60, expected an integer in 100..=10000",
        ),
        (
            "[motor]\nsend_period_ms = 30\n",
            "vehicle.toml:2:18: `motor.reply_timeout_ms`: found 15, expected an integer in 1..=10 (a third of motor.send_period_ms = 30)",
        ),
        ("[motor]\nsprocket_radius_m = 0.0\n", "`motor.sprocket_radius_m`: found 0, expected a number in (0, 1]"),
        (
            "[motor.safety]\ncommand_timout_ms = 500\n",
            "`motor.safety.command_timout_ms`: unknown field `command_timout_ms`",
        ),
    ];
    for (text, want) in cases {
        let msg = load(text).unwrap_err();
        assert!(msg.contains(want), "{text:?}:\n  got  {msg}\n  want {want}");
    }
}
