-- title: The fleet by model: robots, settings tables, devices, inferred inventories
-- param: model_param = model   the global parameter that names a robot's model
-- A robot without that parameter counts under model "(none)"; the last row is the
-- whole fleet.
WITH model AS (
    SELECT robot_id, value AS model
    FROM (
        SELECT p.robot_id, p.value,
               row_number() OVER (PARTITION BY p.robot_id ORDER BY p.position) AS n
        FROM global_param p
        WHERE lower(p.name) = lower(CAST(:model_param AS TEXT))
    ) first_match
    WHERE n = 1
),
per_robot AS (
    SELECT r.id AS robot_id,
           coalesce(m.model, '(none)') AS model,
           (SELECT count(*) FROM module_settings s WHERE s.robot_id = r.id) AS settings,
           (SELECT count(*) FROM logical_device d WHERE d.robot_id = r.id) AS devices,
           (SELECT count(*) FROM logical_device d WHERE d.robot_id = r.id AND d.inferred)
               AS inferred_devices
    FROM robot r LEFT JOIN model m ON m.robot_id = r.id
)
SELECT model, robots, settings, devices, inferred_robots FROM (
    SELECT 0 AS part, model, count(*) AS robots,
           CAST(sum(settings) AS INTEGER) AS settings,
           CAST(sum(devices) AS INTEGER) AS devices,
           CAST(sum(CASE WHEN inferred_devices > 0 THEN 1 ELSE 0 END) AS INTEGER)
               AS inferred_robots
    FROM per_robot GROUP BY model
    UNION ALL
    SELECT 1 AS part, '(fleet)' AS model, count(*) AS robots,
           CAST(coalesce(sum(settings), 0) AS INTEGER),
           CAST(coalesce(sum(devices), 0) AS INTEGER),
           CAST(coalesce(sum(CASE WHEN inferred_devices > 0 THEN 1 ELSE 0 END), 0) AS INTEGER)
    FROM per_robot
) parts
ORDER BY part, model
