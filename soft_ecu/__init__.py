"""soft_ecu"""
