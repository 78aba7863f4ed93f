"""cylarm_tuner"""
