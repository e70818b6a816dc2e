"""leader/model"""
