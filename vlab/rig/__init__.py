"""The rig: main-load histories and the acquisition chain (gauges, LVDT, ADC)."""
