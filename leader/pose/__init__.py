"""leader/pose"""
