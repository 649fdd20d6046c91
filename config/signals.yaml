# Signal catalog of the paper's boiler (a 600 MW tangentially fired coal unit): 49 signals. The
# paper predicts the zone temperatures and flue O2; the flue NOx is a target too, so that the
# controller holds the unit's NOx permit (config/controller.yaml) while it balances the furnace.
# The one source of truth for names, units, roles and limits; see boiler_ctrl/core/catalog.py for the schema.
# valid: physically possible range (outside = bad data). Controllables also take operating
# bounds and max_move_per_tick (largest change the controller may command in one tick).
# kind: what the digital twin simulates for the signal; the controller never reads it.
schema: boiler_ctrl.catalog/1
plant: paper-boiler-600mw
tick_s: 432
signals:
  - {name: zone1_temp_degc, unit: degC, role: target, valid: [400, 1800], kind: zone_temperature, description: "furnace zone 1 gas temperature"}
  - {name: zone2_temp_degc, unit: degC, role: target, valid: [400, 1800], kind: zone_temperature, description: "furnace zone 2 gas temperature"}
  - {name: zone3_temp_degc, unit: degC, role: target, valid: [400, 1800], kind: zone_temperature, description: "furnace zone 3 gas temperature"}
  - {name: zone4_temp_degc, unit: degC, role: target, valid: [400, 1800], kind: zone_temperature, description: "furnace zone 4 gas temperature"}
  - {name: zone5_temp_degc, unit: degC, role: target, valid: [400, 1800], kind: zone_temperature, description: "furnace zone 5 gas temperature"}
  - {name: zone6_temp_degc, unit: degC, role: target, valid: [400, 1800], kind: zone_temperature, description: "furnace zone 6 gas temperature"}
  - {name: o2_left_pct, unit: pct, role: target, valid: [0, 21], kind: flue_o2, description: "flue gas O2, left side (wet)"}
  - {name: o2_right_pct, unit: pct, role: target, valid: [0, 21], kind: flue_o2, description: "flue gas O2, right side (wet)"}
  - {name: load_mw, unit: MW, role: measured, valid: [0, 800], kind: load, description: "generator output"}
  - {name: nox_left_mgnm3, unit: mg/Nm3, role: target, valid: [0, 2500], kind: nox, description: "flue NOx, left side (dry, 6 % O2 reference)"}
  - {name: nox_right_mgnm3, unit: mg/Nm3, role: target, valid: [0, 2500], kind: nox, description: "flue NOx, right side (dry, 6 % O2 reference)"}
  - {name: coal_feed_01_tph, unit: t/h, role: controllable, valid: [0, 60], kind: coal_feed, bounds: [5, 35], max_move_per_tick: 1.5, description: "coal feeder 1 feed rate"}
  - {name: coal_feed_02_tph, unit: t/h, role: controllable, valid: [0, 60], kind: coal_feed, bounds: [5, 35], max_move_per_tick: 1.5, description: "coal feeder 2 feed rate"}
  - {name: coal_feed_03_tph, unit: t/h, role: controllable, valid: [0, 60], kind: coal_feed, bounds: [5, 35], max_move_per_tick: 1.5, description: "coal feeder 3 feed rate"}
  - {name: coal_feed_04_tph, unit: t/h, role: controllable, valid: [0, 60], kind: coal_feed, bounds: [5, 35], max_move_per_tick: 1.5, description: "coal feeder 4 feed rate"}
  - {name: coal_feed_05_tph, unit: t/h, role: controllable, valid: [0, 60], kind: coal_feed, bounds: [5, 35], max_move_per_tick: 1.5, description: "coal feeder 5 feed rate"}
  - {name: coal_feed_06_tph, unit: t/h, role: controllable, valid: [0, 60], kind: coal_feed, bounds: [5, 35], max_move_per_tick: 1.5, description: "coal feeder 6 feed rate"}
  - {name: coal_feed_07_tph, unit: t/h, role: controllable, valid: [0, 60], kind: coal_feed, bounds: [5, 35], max_move_per_tick: 1.5, description: "coal feeder 7 feed rate"}
  - {name: coal_feed_08_tph, unit: t/h, role: controllable, valid: [0, 60], kind: coal_feed, bounds: [5, 35], max_move_per_tick: 1.5, description: "coal feeder 8 feed rate"}
  - {name: coal_feed_09_tph, unit: t/h, role: controllable, valid: [0, 60], kind: coal_feed, bounds: [5, 35], max_move_per_tick: 1.5, description: "coal feeder 9 feed rate"}
  - {name: coal_feed_10_tph, unit: t/h, role: controllable, valid: [0, 60], kind: coal_feed, bounds: [5, 35], max_move_per_tick: 1.5, description: "coal feeder 10 feed rate"}
  - {name: coal_feed_11_tph, unit: t/h, role: controllable, valid: [0, 60], kind: coal_feed, bounds: [5, 35], max_move_per_tick: 1.5, description: "coal feeder 11 feed rate"}
  - {name: coal_feed_12_tph, unit: t/h, role: controllable, valid: [0, 60], kind: coal_feed, bounds: [5, 35], max_move_per_tick: 1.5, description: "coal feeder 12 feed rate"}
  - {name: air_throttle_01_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 1 opening"}
  - {name: air_throttle_02_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 2 opening"}
  - {name: air_throttle_03_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 3 opening"}
  - {name: air_throttle_04_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 4 opening"}
  - {name: air_throttle_05_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 5 opening"}
  - {name: air_throttle_06_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 6 opening"}
  - {name: air_throttle_07_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 7 opening"}
  - {name: air_throttle_08_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 8 opening"}
  - {name: air_throttle_09_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 9 opening"}
  - {name: air_throttle_10_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 10 opening"}
  - {name: air_throttle_11_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 11 opening"}
  - {name: air_throttle_12_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 12 opening"}
  - {name: air_throttle_13_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 13 opening"}
  - {name: air_throttle_14_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 14 opening"}
  - {name: air_throttle_15_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 15 opening"}
  - {name: air_throttle_16_pct, unit: pct, role: controllable, valid: [0, 100], kind: air_throttle, bounds: [20, 95], max_move_per_tick: 5.0, description: "secondary air damper 16 opening"}
  - {name: main_steam_pressure_mpa, unit: MPa, role: measured, valid: [0, 30], kind: main_steam_pressure, description: "main steam pressure"}
  - {name: main_steam_temp_degc, unit: degC, role: measured, valid: [200, 650], kind: main_steam_temperature, description: "main steam temperature"}
  - {name: reheat_steam_temp_degc, unit: degC, role: measured, valid: [200, 650], kind: reheat_temperature, description: "reheat steam temperature"}
  - {name: feedwater_flow_tph, unit: t/h, role: measured, valid: [0, 2500], kind: feedwater_flow, description: "feedwater flow"}
  - {name: total_air_flow_tph, unit: t/h, role: measured, valid: [0, 3500], kind: total_air_flow, description: "total combustion air flow"}
  - {name: furnace_pressure_pa, unit: Pa, role: measured, valid: [-1500, 1500], kind: furnace_pressure, description: "furnace draft pressure"}
  - {name: exit_gas_temp_degc, unit: degC, role: measured, valid: [50, 350], kind: exit_gas_temperature, description: "air heater exit gas temperature"}
  - {name: coal_demand_tph, unit: t/h, role: measured, valid: [0, 420], kind: coal_demand, description: "master fuel demand from the coordinated control"}
  - {name: ambient_temp_degc, unit: degC, role: measured, valid: [-40, 50], kind: ambient_temperature, description: "ambient air temperature"}
  - {name: primary_air_pressure_kpa, unit: kPa, role: measured, valid: [0, 20], kind: primary_air_pressure, description: "primary air header pressure"}
groups:
  zone_temperatures: [zone1_temp_degc, zone2_temp_degc, zone3_temp_degc, zone4_temp_degc, zone5_temp_degc, zone6_temp_degc]
  flue_o2: [o2_left_pct, o2_right_pct]
  flue_nox: [nox_left_mgnm3, nox_right_mgnm3]
  coal_feeders: [coal_feed_01_tph, coal_feed_02_tph, coal_feed_03_tph, coal_feed_04_tph, coal_feed_05_tph, coal_feed_06_tph, coal_feed_07_tph, coal_feed_08_tph, coal_feed_09_tph, coal_feed_10_tph, coal_feed_11_tph, coal_feed_12_tph]
  air_throttles: [air_throttle_01_pct, air_throttle_02_pct, air_throttle_03_pct, air_throttle_04_pct, air_throttle_05_pct, air_throttle_06_pct, air_throttle_07_pct, air_throttle_08_pct, air_throttle_09_pct, air_throttle_10_pct, air_throttle_11_pct, air_throttle_12_pct, air_throttle_13_pct, air_throttle_14_pct, air_throttle_15_pct, air_throttle_16_pct]
