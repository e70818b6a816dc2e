"""leader/data/formats"""
