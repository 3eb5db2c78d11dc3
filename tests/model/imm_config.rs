//! IMM configuration: the official weight table (docs/imm.md §9), the history
//! alignment (docs/imm.md §7.1) and config validation.

use trajtrack::model::imm::{
    HistoryWindow, ImmConfig, ImmConfigError, ImmFrame, ImmVariant, tensor_selection, tensor_specs,
};

#[test]
fn released_table_matches_the_spec_counts() {
    let config = ImmConfig::released();
    let specs = tensor_specs(&config);
    // 161 entries minus the 59 of the training-only future encoder.
    assert_eq!(specs.len(), 102);
    let (pe, params): (Vec<_>, Vec<_>) = specs.iter().partition(|s| s.name.ends_with(".pe"));
    assert_eq!(pe.len(), 2);
    assert!(pe.iter().all(|s| s.shape == [200, 1, 256]));
    let count = |prefix: &str| -> usize {
        params
            .iter()
            .filter(|s| s.name.starts_with(prefix))
            .map(|s| s.numel())
            .sum()
    };
    assert_eq!(count("imm.past_encoder."), 1_187_328);
    assert_eq!(count("imm.trajectory_decoder."), 2_002_242);
    assert_eq!(count("imm."), 3_189_570, "inference path");
    let find = |name: &str| {
        specs
            .iter()
            .find(|s| s.name == name)
            .map(|s| s.shape.clone())
    };
    assert_eq!(
        find("imm.trajectory_decoder.input_fc.weight"),
        Some(vec![256, 36])
    );
    assert_eq!(find("imm.past_encoder.input_fc.weight"), Some(vec![256, 6]));
    assert_eq!(
        find("imm.trajectory_decoder.tf_decoder.layers.1.multihead_attn.value_proj.bias"),
        Some(vec![256])
    );
    assert_eq!(
        find("imm.trajectory_decoder.out_mlp.affine_layers.1.weight"),
        Some(vec![256, 512])
    );
    assert_eq!(
        find("imm.trajectory_decoder.p_z_net.weight"),
        Some(vec![64, 256])
    );
    let mut names: Vec<_> = specs.iter().map(|s| &s.name).collect();
    names.sort();
    names.dedup();
    assert_eq!(names.len(), specs.len(), "duplicate names");
    assert_eq!(
        tensor_selection(&config).ignored_prefixes,
        ["imm.future_encoder."]
    );
}

#[test]
fn mlp_table_uses_the_ablation_modules() {
    let config = ImmConfig {
        variant: ImmVariant::Mlp,
        ..ImmConfig::released()
    };
    let specs = tensor_specs(&config);
    assert!(specs.iter().all(|s| {
        s.name.starts_with("imm.context_encoder.") || s.name.starts_with("imm.future_decoder.")
    }));
    assert!(
        !specs
            .iter()
            .any(|s| s.name.contains("tf_encoder") || s.name.contains("tf_decoder"))
    );
    assert!(
        specs
            .iter()
            .any(|s| s.name == "imm.future_decoder.fuse.weight" && s.shape == [256, 512])
    );
    let selection = tensor_selection(&config);
    assert!(
        selection
            .ignored_prefixes
            .contains(&"imm.future_decoder.tf_decoder.".to_string())
    );
}

#[test]
fn window_follows_the_released_test_rule() {
    let config = ImmConfig::released();
    assert_eq!(config.window(0), None);
    let w = |frames: [usize; 4], future_index| {
        Some(HistoryWindow {
            frames: frames.to_vec(),
            future_index,
        })
    };
    // t ≤ 3: history results[:t], front-padded with frame 0, offset 0.
    assert_eq!(config.window(1), w([0, 0, 0, 0], 0));
    assert_eq!(config.window(3), w([0, 0, 1, 2], 0));
    // 4 ≤ t ≤ 6: history frames 0..3, offset t − 4.
    assert_eq!(config.window(4), w([0, 1, 2, 3], 0));
    assert_eq!(config.window(6), w([0, 1, 2, 3], 2));
    // t ≥ 7: offset 3, newest history frame t − 4.
    assert_eq!(config.window(7), w([0, 1, 2, 3], 3));
    assert_eq!(config.window(20), w([13, 14, 15, 16], 3));
    for t in 1..40 {
        let win = config.window(t).unwrap();
        // The predicted index always lands on frame t.
        assert_eq!(win.frames[3] + 1 + win.future_index, t, "frame {t}");
        // Front padding repeats frame 0: the distinct outputs are the
        // frames before the newest one's successor, at most 4.
        assert_eq!(
            win.distinct_outputs(),
            (win.frames[3] + 1).min(4),
            "frame {t}"
        );
    }
    assert_eq!(config.window(1).unwrap().distinct_outputs(), 1);
    assert_eq!(config.window(3).unwrap().distinct_outputs(), 3);
}

#[test]
fn validation_rejects_unusable_sizes() {
    let ok = ImmConfig::released();
    assert_eq!(ok.validate(), Ok(()));
    let cases = [
        (
            ImmConfig {
                num_heads: 7,
                ..ok.clone()
            },
            "heads",
        ),
        (
            ImmConfig {
                history_len: 1,
                ..ok.clone()
            },
            "history",
        ),
        (
            ImmConfig {
                pe_len: 8,
                ..ok.clone()
            },
            "pe",
        ),
        (
            ImmConfig {
                nz: 0,
                ..ok.clone()
            },
            "nz",
        ),
        (
            ImmConfig {
                out_mlp_dims: vec![512, 0],
                ..ok.clone()
            },
            "mlp",
        ),
        (
            ImmConfig {
                alignment: trajtrack::model::imm::HistoryAlignment {
                    current_future_index: 12,
                },
                ..ok.clone()
            },
            "alignment",
        ),
    ];
    for (config, what) in cases {
        assert!(config.validate().is_err(), "{what} accepted");
    }
    assert_eq!(
        ImmConfig {
            model_dim: 255,
            num_heads: 5,
            ..ok.clone()
        }
        .validate(),
        Err(ImmConfigError::OddWidth(255))
    );
}

#[test]
fn config_round_trips_through_json() {
    let config = ImmConfig::released();
    let json = serde_json::to_string(&config).unwrap();
    assert!(json.contains("\"variant\":\"trajformer\""));
    assert_eq!(serde_json::from_str::<ImmConfig>(&json).unwrap(), config);
    let typo = json.replace("\"seed\"", "\"sead\"");
    assert!(serde_json::from_str::<ImmConfig>(&typo).is_err());
}

#[test]
fn macs_match_the_spec_for_the_released_config() {
    // docs/imm.md §11: about 741 M MACs for K = 5, of which
    // the past encoder is 4.74 M and p_z_net on 5 copies 0.08 M.
    let c = ImmConfig::released();
    let total = c.macs(5).unwrap();
    assert!((total / 741e6 - 1.0).abs() < 0.005, "{total}");
    let decoder = c.macs(1).unwrap() - c.macs(0).unwrap();
    assert!((decoder * 5.0 / 736.2e6 - 1.0).abs() < 0.005, "{decoder}");
    let encoder = c.macs(0).unwrap();
    assert!((encoder / 4.74e6 - 1.0).abs() < 0.005, "{encoder}");
    assert!(ImmConfig::lite().macs(5).unwrap() < total / 10.0);
    let mlp = ImmConfig {
        variant: ImmVariant::Mlp,
        ..ImmConfig::released()
    };
    assert_eq!(mlp.macs(5), None);
}

#[test]
fn lite_config_is_valid() {
    ImmConfig::lite().validate().unwrap();
}

#[test]
fn frame_defaults_to_released_and_rejects_unknown_names() {
    let mut json = serde_json::to_value(ImmConfig::lite()).unwrap();
    assert_eq!(json["frame"], "released");
    // Files written before the field existed are the released frame.
    json.as_object_mut().unwrap().remove("frame");
    let old: ImmConfig = serde_json::from_value(json.clone()).unwrap();
    assert_eq!(old.frame, ImmFrame::Released);
    json["frame"] = "heading_residual".into();
    let heading: ImmConfig = serde_json::from_value(json.clone()).unwrap();
    assert_eq!(heading.frame, ImmFrame::HeadingResidual);
    json["frame"] = "heading".into();
    let err = serde_json::from_value::<ImmConfig>(json).expect_err("unknown frame");
    assert!(err.to_string().contains("heading_residual"), "{err}");
}
