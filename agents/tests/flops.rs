//! The FLOPs of an update counted from a config alone agree with those of the built networks,
//! and with the count by hand for Push DDPG at 3 × 128, with and without a smaller actor batch.

use agents::{Agent, AgentConfig, Algo};

#[test]
fn a_configs_update_flops_are_those_of_its_networks() {
    for algo in [Algo::Ddpg, Algo::Td3, Algo::Sac] {
        for hidden in [vec![128, 128, 128], vec![256, 256]] {
            let mut cfg = AgentConfig::baselines(algo);
            (cfg.input_dim, cfg.action_dim, cfg.batch_size) = (28, 4, 1024);
            cfg.hidden = hidden.clone();
            let built = Agent::new(cfg.clone(), 0).unwrap().update_flops();
            assert_eq!(cfg.update_flops(), built, "{algo} {hidden:?}");
        }
    }
}

#[test]
fn push_ddpg_at_3_by_128_counts_as_by_hand() {
    let mut cfg = AgentConfig::baselines(Algo::Ddpg);
    (cfg.input_dim, cfg.action_dim, cfg.batch_size) = (28, 4, 1024);
    cfg.hidden = vec![128; 3];
    // Multiply-adds a row: actor 28·128 + 2·128·128 + 128·4, critic 32·128 + 2·128·128 + 128;
    // an update is 4 actor and 6 critic forwards' worth (Agent::update_flops), 2 FLOP each.
    let (actor, critic) = (
        28 * 128 + 2 * 128 * 128 + 128 * 4,
        32 * 128 + 2 * 128 * 128 + 128,
    );
    assert_eq!(cfg.update_flops(), 2 * 1024 * (4 * actor + 6 * critic));
}

#[test]
fn an_actor_batch_fraction_scales_only_the_actor_phase() {
    let mut cfg = AgentConfig::baselines(Algo::Ddpg);
    (cfg.input_dim, cfg.action_dim, cfg.batch_size) = (28, 4, 1024);
    cfg.hidden = vec![128; 3];
    cfg.actor_batch_fraction = 0.25;
    let (actor, critic) = (
        28 * 128 + 2 * 128 * 128 + 128 * 4,
        32 * 128 + 2 * 128 * 128 + 128,
    );
    // The critic phase on 1024 rows (target actor, target critic, critic fwd/bwd: 1 actor and 4
    // critic forwards), the actor phase on 256 (3 actor and 2 critic forwards).
    let by_hand = 2 * (1024 * (actor + 4 * critic) + 256 * (3 * actor + 2 * critic));
    assert_eq!(cfg.update_flops(), by_hand);
    assert_eq!(Agent::new(cfg, 0).unwrap().update_flops(), by_hand);
}

#[test]
fn an_actor_batch_fraction_outside_the_batch_or_on_sac_is_refused_by_name() {
    let mut cfg = AgentConfig::baselines(Algo::Ddpg);
    cfg.threads = 2;
    // 256 rows: 1/256 rounds to 1 row, fewer than the 2 threads.
    let cases = [
        (0.0, false),
        (1.0 / 256.0, false),
        (2.0 / 256.0, true),
        (1.0, true),
        (1.01, false),
        (f64::NAN, false),
    ];
    for (f, ok) in cases {
        cfg.actor_batch_fraction = f;
        let r = cfg.validate();
        assert_eq!(r.is_ok(), ok, "actor_batch_fraction {f}: {r:?}");
        if let Err(e) = r {
            assert!(e.to_string().contains("actor_batch_fraction"), "{e}");
        }
    }
    let mut sac = AgentConfig::baselines(Algo::Sac);
    sac.actor_batch_fraction = 0.5;
    let e = sac.validate().unwrap_err();
    assert!(
        e.to_string().contains("actor_batch_fraction") && e.to_string().contains("SAC"),
        "{e}"
    );
}
