"""cylarm_controller_node"""
