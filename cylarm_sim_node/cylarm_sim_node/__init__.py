"""cylarm_sim_node"""
