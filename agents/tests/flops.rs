//! The FLOPs of an update counted from a config alone agree with those of the built networks,
//! and with the count by hand for Push DDPG at 3 × 128.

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
