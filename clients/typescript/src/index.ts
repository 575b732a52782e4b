export * from "./errors.js";
export { type ClientOptions, parseRetryAfter } from "./http.js";
export * from "./kg-api.js";
export * from "./planner.js";
export type { components as KgApiSchemas, paths as KgApiPaths } from "./generated/kg-api.js";
export type { components as PlannerSchemas, paths as PlannerPaths } from "./generated/planner.js";
