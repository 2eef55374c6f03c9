-- title: Devices per robot, one column per device type
-- pivot: robot type count
-- chart: type count
-- Robots whose inventory was inferred from their HAD_* modules (no readable
-- RPD_logical_devices table) have inferred = 1; a robot with no device at all is a
-- row of zeros (inferred = 0 if it has an empty device table).
SELECT r.name AS robot,
       coalesce(i.inferred, CASE WHEN EXISTS (
           SELECT 1 FROM opaque_table o WHERE o.name = r.name || ':RPD_logical_devices'
       ) THEN 0 ELSE 1 END) AS inferred,
       i.type AS type, coalesce(i.count, 0) AS count
FROM robot r
LEFT JOIN v_device_inventory i ON i.robot = r.name
ORDER BY r.position, i.type
