"""hil_common"""
