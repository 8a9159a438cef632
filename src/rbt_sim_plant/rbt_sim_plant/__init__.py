"""rbt_sim_plant."""
