"""leader/sparse"""
