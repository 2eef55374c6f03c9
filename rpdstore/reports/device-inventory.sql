-- title: Devices per robot, one column per device type
-- pivot: robot type count
-- chart: type count
-- Robots whose inventory was inferred from their HAD_* modules (no
-- RPD_logical_devices table) have inferred = 1.
SELECT i.robot AS robot, i.inferred AS inferred, i.type AS type, i.count AS count
FROM v_device_inventory i
JOIN robot r ON r.name = i.robot
ORDER BY r.position, i.type
