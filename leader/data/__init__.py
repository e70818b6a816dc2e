"""leader/data"""
